/* kb_regmap.c — ABCD word packing and the frame's register blocks (kb_regmap.h).
 *
 * Hand-written on purpose: libmodbus 3.1.6's modbus_set_float_abcd/dcba swap the
 * words (SPEC §9), and it has no 64-bit helpers at all. Bit patterns go through
 * memcpy, the only aliasing-safe type pun in C. */
#include "kb_regmap.h"

#include "kb_error.h"

#include <string.h>

void kb_reg_set_u32(uint16_t *r, uint32_t v)
{
    r[0] = (uint16_t)(v >> 16);
    r[1] = (uint16_t)(v & 0xFFFFu);
}

uint32_t kb_reg_get_u32(const uint16_t *r)
{
    return ((uint32_t)r[0] << 16) | r[1];
}

void kb_reg_set_f32(uint16_t *r, float v)
{
    uint32_t u;
    memcpy(&u, &v, sizeof u);
    kb_reg_set_u32(r, u);
}

float kb_reg_get_f32(const uint16_t *r)
{
    uint32_t u = kb_reg_get_u32(r);
    float v;
    memcpy(&v, &u, sizeof v);
    return v;
}

void kb_reg_set_u64(uint16_t *r, uint64_t v)
{
    for (int i = 0; i < 4; i++)
        r[i] = (uint16_t)(v >> (48 - 16 * i));
}

uint64_t kb_reg_get_u64(const uint16_t *r)
{
    uint64_t v = 0;
    for (int i = 0; i < 4; i++)
        v = (v << 16) | r[i];
    return v;
}

void kb_reg_set_f64(uint16_t *r, double v)
{
    uint64_t u;
    memcpy(&u, &v, sizeof u);
    kb_reg_set_u64(r, u);
}

double kb_reg_get_f64(const uint16_t *r)
{
    uint64_t u = kb_reg_get_u64(r);
    double v;
    memcpy(&v, &u, sizeof v);
    return v;
}

double kb_reg_f32_round(double v)
{
    return (double)(float)v;
}

void kb_regmap_pack_cmd(const kb_frame_cmd *c, uint16_t *regs)
{
    regs[KB_CMD_CONTROL] = c->control;
    regs[KB_CMD_RUN] = c->run;
    regs[KB_CMD_SEQ] = c->seq;
    regs[KB_CMD_RESERVED] = 0;
    kb_reg_set_f32(regs + KB_CMD_POSITION, (float)c->position_cmd);
}

void kb_regmap_unpack_cmd(const uint16_t *regs, kb_frame_cmd *c)
{
    c->control = regs[KB_CMD_CONTROL];
    c->run = regs[KB_CMD_RUN];
    c->seq = regs[KB_CMD_SEQ];
    c->position_cmd = kb_reg_get_f32(regs + KB_CMD_POSITION);
}

void kb_regmap_pack_meas(const kb_frame_meas *m, uint16_t *regs)
{
    regs[KB_MEAS_STATUS] = m->status;
    regs[KB_MEAS_INTERLOCK] = m->interlock;
    regs[KB_MEAS_SEQ] = m->seq;
    regs[KB_MEAS_RUN] = m->run;
    kb_reg_set_u32(regs + KB_MEAS_SAMPLE, m->sample);
    kb_reg_set_f64(regs + KB_MEAS_CLOCK, m->clock);
    kb_reg_set_f64(regs + KB_MEAS_RUN_TIME, m->run_time);
    kb_reg_set_f32(regs + KB_MEAS_POSITION, (float)m->position);
    kb_reg_set_f32(regs + KB_MEAS_FORCE, (float)m->force);
    kb_reg_set_f32(regs + KB_MEAS_POSITION_CMD, (float)m->position_cmd);
    kb_reg_set_u32(regs + KB_MEAS_RUN_SAMPLE, m->run_sample);
}

void kb_regmap_unpack_meas(const uint16_t *regs, kb_frame_meas *m)
{
    m->status = regs[KB_MEAS_STATUS];
    m->interlock = regs[KB_MEAS_INTERLOCK];
    m->seq = regs[KB_MEAS_SEQ];
    m->run = regs[KB_MEAS_RUN];
    m->sample = kb_reg_get_u32(regs + KB_MEAS_SAMPLE);
    m->clock = kb_reg_get_f64(regs + KB_MEAS_CLOCK);
    m->run_time = kb_reg_get_f64(regs + KB_MEAS_RUN_TIME);
    m->position = kb_reg_get_f32(regs + KB_MEAS_POSITION);
    m->force = kb_reg_get_f32(regs + KB_MEAS_FORCE);
    m->position_cmd = kb_reg_get_f32(regs + KB_MEAS_POSITION_CMD);
    m->run_sample = kb_reg_get_u32(regs + KB_MEAS_RUN_SAMPLE);
}

void kb_regmap_pack_info(const kb_frame_info *i, uint16_t *regs)
{
    regs[KB_INFO_VERSION] = i->version;
    regs[KB_INFO_MAGIC] = i->magic;
    regs[KB_INFO_DIAL_FLEXION] = i->dial_flexion;
    regs[KB_INFO_DIAL_EXTENSION] = i->dial_extension;
    kb_reg_set_f32(regs + KB_INFO_SAFE_POSITION, (float)i->safe_position);
    kb_reg_set_f32(regs + KB_INFO_STROKE_MIN, (float)i->stroke_min);
    kb_reg_set_f32(regs + KB_INFO_STROKE_MAX, (float)i->stroke_max);
    kb_reg_set_f32(regs + KB_INFO_VELOCITY_MAX, (float)i->velocity_max);
    kb_reg_set_f32(regs + KB_INFO_FORCE_MAX, (float)i->force_max);
    kb_reg_set_f32(regs + KB_INFO_RATE, (float)i->rate_hz);
    regs[KB_INFO_CLOCK_MODE] = i->clock_mode;
    regs[KB_INFO_RESERVED] = 0;
}

int kb_regmap_unpack_info(const uint16_t *regs, kb_frame_info *i)
{
    i->version = regs[KB_INFO_VERSION];
    i->magic = regs[KB_INFO_MAGIC];
    i->dial_flexion = regs[KB_INFO_DIAL_FLEXION];
    i->dial_extension = regs[KB_INFO_DIAL_EXTENSION];
    i->safe_position = kb_reg_get_f32(regs + KB_INFO_SAFE_POSITION);
    i->stroke_min = kb_reg_get_f32(regs + KB_INFO_STROKE_MIN);
    i->stroke_max = kb_reg_get_f32(regs + KB_INFO_STROKE_MAX);
    i->velocity_max = kb_reg_get_f32(regs + KB_INFO_VELOCITY_MAX);
    i->force_max = kb_reg_get_f32(regs + KB_INFO_FORCE_MAX);
    i->rate_hz = kb_reg_get_f32(regs + KB_INFO_RATE);
    i->clock_mode = regs[KB_INFO_CLOCK_MODE];
    if (i->magic != KB_REGMAP_MAGIC)
        return kb_error(KB_EFORMAT, "register %d holds 0x%04X, not the kneebench magic 0x%04X: "
                        "not a kneebench frame register map",
                        KB_REG_INFO_BASE + KB_INFO_MAGIC, i->magic, KB_REGMAP_MAGIC);
    if (i->version != KB_REGMAP_VERSION)
        return kb_error(KB_EFORMAT, "frame register map version %u, this program speaks %d",
                        i->version, KB_REGMAP_VERSION);
    return KB_OK;
}

static int reg_writable(int a)
{
    if (a >= KB_REG_CMD_BASE && a < KB_REG_CMD_BASE + KB_REG_CMD_COUNT)
        return 1;
    if (a >= KB_REG_INFO_BASE + KB_INFO_DIAL_FLEXION &&
        a < KB_REG_INFO_BASE + KB_INFO_SAFE_POSITION + 2)
        return 1;
    return 0;
}

int kb_regmap_writable(int addr, int count)
{
    if (count <= 0 || addr < 0 || addr + count > KB_REG_MAP_SIZE)
        return 0;
    for (int a = addr; a < addr + count; a++)
        if (!reg_writable(a))
            return 0;
    return 1;
}
