/* Register map (kb_regmap.h): ABCD packing against known bit patterns (SPEC §9:
 * 123456.0f <-> 0x47F1 0x2000), agreement with libmodbus's modbus_get_float_abcd (the
 * half of libmodbus that is right), round trips of every block, and the map's
 * consistency: blocks do not overlap, the per-sample exchange fits FC 0x17. */
#include "kb_error.h"
#include "kb_regmap.h"
#include "kb_test.h"

#include <modbus.h>
#include <string.h>

int main(void)
{
    uint16_t r[4];

    kb_reg_set_f32(r, 123456.0f);
    KB_CHECK(r[0] == 0x47F1 && r[1] == 0x2000, "123456.0f -> %04X %04X, want 47F1 2000", r[0], r[1]);
    r[0] = 0x47F1;
    r[1] = 0x2000;
    KB_CHECK(kb_reg_get_f32(r) == 123456.0f, "47F1 2000 -> %g", (double)kb_reg_get_f32(r));
    KB_CHECK(modbus_get_float_abcd(r) == 123456.0f, "libmodbus reads our ABCD as %g",
             (double)modbus_get_float_abcd(r));
    kb_reg_set_f32(r, -1.5f); /* 0xBFC00000 */
    KB_CHECK(r[0] == 0xBFC0 && r[1] == 0x0000, "-1.5f -> %04X %04X", r[0], r[1]);
    kb_reg_set_f32(r, 0.023f);
    KB_CHECK(modbus_get_float_abcd(r) == 0.023f, "libmodbus agrees at 0.023");

    kb_reg_set_u32(r, 0x12345678u);
    KB_CHECK(r[0] == 0x1234 && r[1] == 0x5678, "u32 word order %04X %04X", r[0], r[1]);
    KB_CHECK(kb_reg_get_u32(r) == 0x12345678u, "u32 round trip");

    kb_reg_set_f64(r, 1.0); /* 0x3FF0000000000000 */
    KB_CHECK(r[0] == 0x3FF0 && r[1] == 0 && r[2] == 0 && r[3] == 0, "f64 1.0 -> %04X %04X %04X %04X",
             r[0], r[1], r[2], r[3]);
    kb_reg_set_u64(r, 0x0123456789ABCDEFull);
    KB_CHECK(r[0] == 0x0123 && r[1] == 0x4567 && r[2] == 0x89AB && r[3] == 0xCDEF, "u64 word order");
    double vals[] = {0.0, -0.0, 1.0 / 361.4, 12345.678901234567, -9.87654321e-7, 1e300};
    for (size_t i = 0; i < sizeof vals / sizeof vals[0]; i++) {
        kb_reg_set_f64(r, vals[i]);
        double back = kb_reg_get_f64(r);
        KB_CHECK(memcmp(&back, &vals[i], sizeof back) == 0, "f64 round trip of %.17g", vals[i]);
        float f = (float)vals[i];
        kb_reg_set_f32(r, f);
        KB_CHECK(kb_reg_get_f32(r) == f || (f != f), "f32 round trip of %g", (double)f);
        KB_CHECK(kb_reg_f32_round(vals[i]) == (double)f, "f32_round of %g", vals[i]);
    }

    /* Blocks round trip. */
    uint16_t cmdr[KB_REG_CMD_COUNT], measr[KB_REG_MEAS_COUNT], infor[KB_REG_INFO_COUNT];
    kb_frame_cmd c = {KB_CTL_ENABLE | KB_CTL_CLEAR, 7, 65535, 0.0123456789}, c2;
    kb_regmap_pack_cmd(&c, cmdr);
    kb_regmap_unpack_cmd(cmdr, &c2);
    KB_CHECK(c2.control == c.control && c2.run == 7 && c2.seq == 65535, "cmd words");
    KB_CHECK(c2.position_cmd == kb_reg_f32_round(c.position_cmd), "cmd position as f32");
    KB_CHECK(cmdr[KB_CMD_RESERVED] == 0, "reserved written as 0");

    kb_frame_meas m = {KB_ST_ENABLED | KB_ST_RUN, KB_IL_FORCE, 42, 3, 4000000000u, 3000u,
                       12345.678, 8.3, 0.0201, -512.25, 0.02};
    kb_frame_meas m2;
    kb_regmap_pack_meas(&m, measr);
    kb_regmap_unpack_meas(measr, &m2);
    KB_CHECK(m2.status == m.status && m2.interlock == m.interlock && m2.seq == 42 && m2.run == 3,
             "meas words");
    KB_CHECK(m2.sample == 4000000000u && m2.run_sample == 3000u, "meas counters");
    KB_CHECK(m2.clock == m.clock && m2.run_time == m.run_time, "meas clocks are exact f64");
    KB_CHECK(m2.position == kb_reg_f32_round(0.0201) && m2.force == -512.25 &&
                 m2.position_cmd == kb_reg_f32_round(0.02),
             "meas f32 values");
    /* A known pattern at a known place: force at register 32-33 (offset 16). */
    kb_reg_set_f32(measr + KB_MEAS_FORCE, 123456.0f);
    KB_CHECK(measr[16] == 0x47F1 && measr[17] == 0x2000, "force at offset 16");

    kb_frame_info in = {KB_REGMAP_VERSION, KB_REGMAP_MAGIC, 90, 180, 0.005, -0.005, 0.045, 0.5,
                        5000, KB_FRAME_RATE_HZ, KB_CLOCK_LOCKSTEP};
    kb_frame_info in2;
    kb_regmap_pack_info(&in, infor);
    KB_CHECK(kb_regmap_unpack_info(infor, &in2) == KB_OK, "info unpacks");
    KB_CHECK(in2.dial_flexion == 90 && in2.dial_extension == 180 && in2.clock_mode == KB_CLOCK_LOCKSTEP,
             "info words");
    KB_CHECK_CLOSE(in2.rate_hz, 361.4, 1e-4, "rate as f32");
    KB_CHECK(in2.stroke_max == kb_reg_f32_round(0.045), "stroke_max as f32");
    infor[KB_INFO_MAGIC] = 0x1234;
    KB_CHECK(kb_regmap_unpack_info(infor, &in2) == KB_EFORMAT, "wrong magic refused");
    infor[KB_INFO_MAGIC] = KB_REGMAP_MAGIC;
    infor[KB_INFO_VERSION] = 99;
    KB_CHECK(kb_regmap_unpack_info(infor, &in2) == KB_EFORMAT, "wrong version refused");

    /* Map consistency. */
    KB_CHECK(KB_REG_CMD_COUNT <= KB_FC17_MAX_WRITE, "command block fits one FC 0x17 write");
    KB_CHECK(KB_REG_MEAS_COUNT <= KB_FC17_MAX_READ, "measurement block fits one FC 0x17 read");
    KB_CHECK(KB_REG_CMD_BASE + KB_REG_CMD_COUNT <= KB_REG_MEAS_BASE, "cmd before meas, no overlap");
    KB_CHECK(KB_REG_MEAS_BASE + KB_REG_MEAS_COUNT <= KB_REG_INFO_BASE, "meas before info, no overlap");
    KB_CHECK(KB_REG_MAP_SIZE == KB_REG_INFO_BASE + KB_REG_INFO_COUNT, "map size");
    /* 32/64-bit fields must fit inside their block. */
    KB_CHECK(KB_CMD_POSITION + 2 <= KB_REG_CMD_COUNT, "position_cmd inside cmd block");
    KB_CHECK(KB_MEAS_RUN_SAMPLE + 2 <= KB_REG_MEAS_COUNT, "run_sample inside meas block");
    KB_CHECK(KB_MEAS_CLOCK + 4 <= KB_MEAS_RUN_TIME && KB_MEAS_RUN_TIME + 4 <= KB_MEAS_POSITION,
             "f64 fields do not overlap");
    KB_CHECK(KB_INFO_RATE + 2 <= KB_INFO_CLOCK_MODE, "rate inside info block");

    KB_CHECK(kb_regmap_writable(KB_REG_CMD_BASE, KB_REG_CMD_COUNT), "command block writable");
    KB_CHECK(!kb_regmap_writable(KB_REG_MEAS_BASE, 1), "measurement read-only");
    KB_CHECK(!kb_regmap_writable(0, KB_REG_CMD_COUNT + 1), "write past the command block refused");
    KB_CHECK(kb_regmap_writable(KB_REG_INFO_BASE + KB_INFO_DIAL_FLEXION, 4), "dials + safe writable");
    KB_CHECK(!kb_regmap_writable(KB_REG_INFO_BASE + KB_INFO_STROKE_MIN, 2), "stroke read-only");
    KB_CHECK(!kb_regmap_writable(KB_REG_INFO_BASE, 1), "version read-only");
    KB_CHECK(!kb_regmap_writable(KB_REG_MAP_SIZE - 1, 2), "beyond the map refused");
    return kb_test_done("test_regmap");
}
