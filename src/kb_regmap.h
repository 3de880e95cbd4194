/* kb_regmap.h — the load frame's Modbus register map (kneebench-registers(7)) and the
 * word packing of 32/64-bit values into 16-bit registers.
 *
 * Word order: "ABCD", big-endian throughout. A 32-bit value occupies two consecutive
 * registers, the most significant 16 bits first (float 123456.0f = 0x47F12000 ->
 * regs 0x47F1, 0x2000). A 64-bit value occupies four registers, most significant word
 * first. We pack ourselves: libmodbus 3.1.6's modbus_set_float_abcd/dcba produce the
 * wrong word order (SPEC §9); modbus_get_float_abcd agrees with ours.
 *
 * One sample = ONE FC 0x17 (read/write multiple registers) exchange: write the COMMAND
 * block (6 registers), read the MEASUREMENT block (22 registers). Both blocks are
 * holding registers (FC 0x17 only addresses holding registers). The frame applies the
 * write first, then answers with the measurement block. FC 0x17 limits: at most 121
 * registers written and 125 read per exchange; both blocks are far below.
 *
 * All blocks are holding registers at the default addresses below; the frame mirrors
 * every holding register into the input register with the same address (FC 0x04 reads
 * the same values), so a monitor such as `mbpoll -t 3` or `-t 4` sees the same map.
 * Registers of the measurement and info blocks marked RO are read-only: a write there
 * is answered with exception 2 (illegal data address).
 *
 *  COMMAND block, base KB_REG_CMD_BASE = 0, written every sample (RW)
 *   off reg  type   name           units  meaning
 *    0   0   u16    control        bits   KB_CTL_*: ENABLE, SAFE, CLEAR
 *    1   1   u16    run            1      run number; a change starts a new run (run
 *                                         clock and run sample counter restart at 0)
 *    2   2   u16    seq            1      sequence number, echoed in the measurement
 *    3   3   u16    reserved       -      write 0
 *    4   4   f32    position_cmd   m      commanded piston displacement (x of SPEC §1)
 *
 *  MEASUREMENT block, base KB_REG_MEAS_BASE = 16, read every sample (RO)
 *    0  16   u16    status         bits   KB_ST_*
 *    1  17   u16    interlock      bits   KB_IL_*: latched frame interlock causes
 *    2  18   u16    seq            1      seq of the command applied last
 *    3  19   u16    run            1      run number in effect
 *    4  20   u32    sample         1      frame sample counter (ticks of 1/KB_FRAME_RATE_HZ)
 *    6  22   f64    clock          s      frame clock since the frame started
 *   10  26   f64    run_time       s      frame clock since the current run started
 *   14  30   f32    position       m      measured piston displacement
 *   16  32   f32    force          N      measured cylinder force (SPEC §1 sign)
 *   18  34   f32    position_cmd   m      command in effect (after clamping to stroke)
 *   20  36   u32    run_sample     1      samples since the current run started
 *
 *  INFO / SETUP block, base KB_REG_INFO_BASE = 64, read or written occasionally
 *    0  64   u16    map_version    1      KB_REGMAP_VERSION (RO)
 *    1  65   u16    magic          -      KB_REGMAP_MAGIC 0x4B42 "KB" (RO)
 *    2  66   u16    dial_flexion   deg    0, 90 or 180 (RW; emulator only: a real frame
 *    3  67   u16    dial_extension deg    has no dials to set, the operator turns them)
 *    4  68   f32    safe_position  m      where SAFE and interlocks send the actuator (RW)
 *    6  70   f32    stroke_min     m      actuator stroke limits (RO)
 *    8  72   f32    stroke_max     m
 *   10  74   f32    velocity_max   m/s    servo velocity limit (RO)
 *   12  76   f32    force_max      N      load cell range; |force| beyond trips (RO)
 *   14  78   f32    rate_hz        Hz     the frame's sample rate, KB_FRAME_RATE_HZ (RO)
 *   16  80   u16    clock_mode     -      KB_CLOCK_REALTIME or KB_CLOCK_LOCKSTEP (RO)
 *   17  81   u16    reserved
 *  (map ends at register 82; KB_REG_MAP_SIZE)
 *
 * Semantics (emulator; a gateway in front of a real frame should behave alike):
 * - A measurement is taken at the moment the exchange is served, i.e. it reflects the
 *   commands of earlier exchanges; the command just written acts from then on. In
 *   lockstep each FC 0x17 exchange that writes the command block advances the frame by
 *   exactly one period 1/KB_FRAME_RATE_HZ after the reply is built; in real time the frame
 *   follows CLOCK_MONOTONIC. Other reads (FC 0x03/0x04) never advance the clock.
 * - ENABLE clear: the servo holds the position it had. SAFE (or a latched interlock):
 *   the servo ramps from where it is to safe_position at a gentle speed (emulator:
 *   0.02 m/s; a step would overload the load cell), ignoring position_cmd.
 *   CLEAR: latched interlock causes are cleared (the cause must be gone).
 * - A new run number restarts run_time and run_sample at 0 in that very exchange (so
 *   the first sample of a run has run_time 0) and resets the cylinder's internal
 *   state the way the thesis model assumes at run start (swing latch L = 0).
 */
#ifndef KB_REGMAP_H
#define KB_REGMAP_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define KB_REGMAP_VERSION 1
#define KB_REGMAP_MAGIC 0x4B42u
/* The frame rate [Hz]: the thesis rig's sample rate, the one constant every default and
 * help text takes it from (KB_FRAME_RATE_TEXT: the same as a string literal). */
#define KB_FRAME_RATE_HZ 361.4
#define KB_FRAME_RATE_TEXT KB_STRINGIFY_(KB_FRAME_RATE_HZ)
#define KB_STRINGIFY_(x) KB_STRINGIFY__(x)
#define KB_STRINGIFY__(x) #x

/* FC 0x17 limits (Modbus application protocol v1.1b3, §6.17). */
#define KB_FC17_MAX_WRITE 121
#define KB_FC17_MAX_READ 125

/* ---- command block ---- */
#define KB_REG_CMD_BASE 0
enum {
    KB_CMD_CONTROL = 0,
    KB_CMD_RUN = 1,
    KB_CMD_SEQ = 2,
    KB_CMD_RESERVED = 3,
    KB_CMD_POSITION = 4, /* f32 */
    KB_REG_CMD_COUNT = 6
};
/* control bits */
enum {
    KB_CTL_ENABLE = 1u << 0, /* servo follows position_cmd */
    KB_CTL_SAFE = 1u << 1,   /* go to safe_position (software interlock, end of test) */
    KB_CTL_CLEAR = 1u << 2   /* clear latched interlocks */
};

/* ---- measurement block ---- */
#define KB_REG_MEAS_BASE 16
enum {
    KB_MEAS_STATUS = 0,
    KB_MEAS_INTERLOCK = 1,
    KB_MEAS_SEQ = 2,
    KB_MEAS_RUN = 3,
    KB_MEAS_SAMPLE = 4,        /* u32 */
    KB_MEAS_CLOCK = 6,         /* f64 */
    KB_MEAS_RUN_TIME = 10,     /* f64 */
    KB_MEAS_POSITION = 14,     /* f32 */
    KB_MEAS_FORCE = 16,        /* f32 */
    KB_MEAS_POSITION_CMD = 18, /* f32 */
    KB_MEAS_RUN_SAMPLE = 20,   /* u32 */
    KB_REG_MEAS_COUNT = 22
};
/* status bits */
enum {
    KB_ST_ENABLED = 1u << 0,   /* servo is following position_cmd */
    KB_ST_SAFE = 1u << 1,      /* moving to / holding safe_position (SAFE or interlock) */
    KB_ST_AT_SAFE = 1u << 2,   /* within 10 µm of safe_position and at rest */
    KB_ST_INTERLOCK = 1u << 3, /* a frame interlock is latched (see interlock word) */
    KB_ST_RUN = 1u << 4,       /* run number is non-zero */
    KB_ST_LOCKSTEP = 1u << 5,  /* clock is lockstep */
    KB_ST_EMULATOR = 1u << 6,  /* this frame is the emulator (dial registers work) */
    KB_ST_SATURATED = 1u << 7, /* servo hit its velocity limit since the last exchange */
    KB_ST_CLAMPED = 1u << 8    /* position_cmd was outside the stroke and was clamped */
};
/* interlock cause bits (latched until CLEAR) */
enum {
    KB_IL_FORCE = 1u << 0,  /* |force| exceeded force_max */
    KB_IL_STROKE = 1u << 1  /* measured position outside the stroke limits */
};

/* ---- info / setup block ---- */
#define KB_REG_INFO_BASE 64
enum {
    KB_INFO_VERSION = 0,
    KB_INFO_MAGIC = 1,
    KB_INFO_DIAL_FLEXION = 2,
    KB_INFO_DIAL_EXTENSION = 3,
    KB_INFO_SAFE_POSITION = 4, /* f32 */
    KB_INFO_STROKE_MIN = 6,    /* f32 */
    KB_INFO_STROKE_MAX = 8,    /* f32 */
    KB_INFO_VELOCITY_MAX = 10, /* f32 */
    KB_INFO_FORCE_MAX = 12,    /* f32 */
    KB_INFO_RATE = 14,         /* f32 */
    KB_INFO_CLOCK_MODE = 16,
    KB_INFO_RESERVED = 17,
    KB_REG_INFO_COUNT = 18
};
enum { KB_CLOCK_REALTIME = 0, KB_CLOCK_LOCKSTEP = 1 };

#define KB_REG_MAP_SIZE (KB_REG_INFO_BASE + KB_REG_INFO_COUNT)

/* ---- word packing (ABCD) ---- */
void kb_reg_set_u32(uint16_t *r, uint32_t v);
uint32_t kb_reg_get_u32(const uint16_t *r);
void kb_reg_set_f32(uint16_t *r, float v);
float kb_reg_get_f32(const uint16_t *r);
void kb_reg_set_u64(uint16_t *r, uint64_t v);
uint64_t kb_reg_get_u64(const uint16_t *r);
void kb_reg_set_f64(uint16_t *r, double v);
double kb_reg_get_f64(const uint16_t *r);

/* ---- blocks as structs ---- */
typedef struct kb_frame_cmd {
    uint16_t control, run, seq;
    double position_cmd; /* m; travels as f32 */
} kb_frame_cmd;

typedef struct kb_frame_meas {
    uint16_t status, interlock, seq, run;
    uint32_t sample, run_sample;
    double clock, run_time;              /* s, f64 */
    double position, force, position_cmd; /* m, N, m; travel as f32 */
} kb_frame_meas;

typedef struct kb_frame_info {
    uint16_t version, magic;
    uint16_t dial_flexion, dial_extension;
    double safe_position, stroke_min, stroke_max, velocity_max, force_max, rate_hz;
    uint16_t clock_mode;
} kb_frame_info;

/* Pack into / unpack from a block's registers (regs[0] = the block's first register;
 * arrays of KB_REG_*_COUNT). Values travelling as f32 are rounded to float. */
void kb_regmap_pack_cmd(const kb_frame_cmd *c, uint16_t *regs);
void kb_regmap_unpack_cmd(const uint16_t *regs, kb_frame_cmd *c);
void kb_regmap_pack_meas(const kb_frame_meas *m, uint16_t *regs);
void kb_regmap_unpack_meas(const uint16_t *regs, kb_frame_meas *m);
void kb_regmap_pack_info(const kb_frame_info *i, uint16_t *regs);
/* KB_EFORMAT when magic or version do not match (not a kneebench frame map). */
int kb_regmap_unpack_info(const uint16_t *regs, kb_frame_info *i);

/* Value as it arrives through an f32 register: (double)(float)v. Generators use it so
 * that their data equals what a recording through the frame would hold. */
double kb_reg_f32_round(double v);

/* Is [addr, addr+count) writable by a client? (command block, dial and safe_position
 * registers). Used by the emulator to refuse writes to read-only registers. */
int kb_regmap_writable(int addr, int count);

#ifdef __cplusplus
}
#endif
#endif
