/* kb_world.h — the emulated load frame: a servo actuator following the position
 * command, a knee cylinder whose force is the 4-phase model with thesis Table 2
 * coefficients per dial setting plus optional physical effects (SPEC §7) and sensor
 * noise; and kb_emu, the register-level frame around them (kneebench-registers(7)),
 * shared by the Modbus server `kneebench frame` and the test campaign generator, so
 * both step the world exactly alike.
 *
 * A "world" (kneebench-frame(1), WORLD FILE) selects the effects, their parameters,
 * the noise and the seed. Nothing about it is ever written into recorded data.
 */
#ifndef KB_WORLD_H
#define KB_WORLD_H

#include <stddef.h>
#include <stdint.h>

#include "kb_effects.h"
#include "kb_model.h"
#include "kb_world_params.h"

#ifdef __cplusplus
extern "C" {
#endif


/* Clean world: Table 2 coefficients, SPEC switches, default servo, no effect, no noise,
 * seed 1. */
int kb_world_params_clean(kb_world_params *p);
/* The DEFAULT world (src/data/default.world, built in): effects chosen so the
 * toolkit's 4-phase fits look like the thesis's. */
int kb_world_params_default(kb_world_params *p);
/* Read a world file (libconfig syntax). Starts from the clean world: a file holds
 * exactly the effects it names. Unknown settings, bad values: KB_EFORMAT/KB_ERANGE
 * naming file and line. */
int kb_world_params_read(const char *path, kb_world_params *p);
int kb_world_params_parse(const char *text, const char *name, kb_world_params *p);
int kb_world_params_check(const kb_world_params *p);

/* Thesis Table 2 coefficients for a dial setting, coef[12] as [phase][c,k,f]
 * (the layout kb_model_force takes). KB_EINVAL unless dials are 0, 90 or 180. */
int kb_world_table2(int dial_flexion, int dial_extension, double *coef);
/* Parse a table in the layout of shared/data/thesis-table2-4phase.csv into coef. */
int kb_world_parse_table(const char *text, const char *name,
                         double coef[3][3][KB_WORLD_NPHASES][KB_COEF_PER_PHASE]);

/* Servo closed loop: second order xdd = wn^2 (u - x) - 2 zeta wn xd,
 * wn = 2 pi bandwidth_hz, velocity limited to +-velocity_max, position stopped at the
 * stroke; the setpoint u ramps to each new command over one frame period. */
typedef struct kb_world kb_world;

/* The clock the drifts grow with (issue 21, item 4; kneebench-frame(1), the drift
 * clock). kneebench diagnose measures offset_drift and viscosity_drift on the bench's
 * clock, each run's `started` plus time within the run, when the runs' starts are
 * consistent with their lengths; otherwise on each run's own clock (src/diagnose/
 * timebase.c). The world's drifts must grow on the clock diagnose will read, or the
 * record holds a drift diagnose cannot describe (a saw-tooth against one line):
 *  RUN    time since the run started, restarting at every run: where the runs' starts
 *         are not the bench's clock — a lockstep frame records faster than its starts
 *         advance, and in-process records (tests, generators) stamp no bench time —
 *         and diagnose then falls back to the run clock. The default of kb_world_new.
 *  BENCH  the world's own clock from the first run's start on, continuing through
 *         runs and the holds between them (the world is stepped there too): a frame
 *         in real time, whose runs' starts (the daemon's wall clock at each run's
 *         first exchange) are that clock's. The drift time is 0 before the first run.
 * Only the drifts take it: mains_hum keeps the run's time (diagnose fits its phase on
 * it), as does wear (its t0 is a time into the run, kneebench-trend's subject). */
typedef enum kb_drift_clock {
    KB_DRIFT_CLOCK_RUN = 0,
    KB_DRIFT_CLOCK_BENCH
} kb_drift_clock;

typedef struct kb_world_state {
    double t, t_run;       /* s: world clock, time since the run started */
    double t_drift;        /* s: the drifts' time on the world's drift clock */
    double x, v, a;        /* piston displacement, velocity, acceleration (servo state) */
    double u;              /* servo target in effect */
    double L;              /* swing latch */
    double w;              /* Dahl hysteresis state (0 without the effect) */
    double force_model;    /* cylinder force before force_lag and sensor effects */
    double force;          /* noiseless force at the load cell */
    int saturated;         /* velocity limit or stroke stop reached since last cleared */
    int stopped;           /* at a stroke end */
} kb_world_state;

int kb_world_new(const kb_world_params *p, kb_world **out);
void kb_world_free(kb_world *w);
const kb_world_params *kb_world_get_params(const kb_world *w);
/* Select the coefficients of a dial setting (0, 90, 180). */
int kb_world_set_dials(kb_world *w, int dial_flexion, int dial_extension);
/* Put the piston at rest at x (no motion, latch 0); also the servo target. */
void kb_world_place(kb_world *w, double x);
/* New run: run clock 0, latch L = 0 (SPEC §4), force lag settled on the present force,
 * noise generator reseeded from (seed, run) so a run's noise does not depend on what
 * happened before it. */
void kb_world_start_run(kb_world *w, unsigned run);
/* Choose the drifts' clock (above). BENCH starts counting at the next run start.
 * KB_EINVAL for another value. */
int kb_world_set_drift_clock(kb_world *w, kb_drift_clock c);
kb_drift_clock kb_world_get_drift_clock(const kb_world *w);
/* "run" or "bench" (what kneebench frame logs). */
const char *kb_drift_clock_name(kb_drift_clock c);
/* Servo target (clamped to the stroke); returns 1 when it was clamped. */
int kb_world_command(kb_world *w, double u);
/* Advance servo and cylinder by dt > 0 (the servo in substeps of at most 1/8 of a
 * frame period, the latch and lag exactly over dt, the Dahl state exactly over each
 * substep in which the piston moves one way: kb_dahl_step). */
int kb_world_step(kb_world *w, double dt);
void kb_world_get_state(const kb_world *w, kb_world_state *s);
void kb_world_clear_saturated(kb_world *w);
/* One sensor reading: the state plus noise (draws from the generator). */
void kb_world_measure(kb_world *w, double *position, double *force);

/* ---- the frame at register level ---- */
typedef struct kb_emu kb_emu;

/* clock_mode: KB_CLOCK_LOCKSTEP or KB_CLOCK_REALTIME (kb_regmap.h). The actuator starts
 * at rest at the safe position, dials 0/0. The world's drift clock follows the clock
 * mode: BENCH in real time, RUN in lockstep (kb_drift_clock says why). */
int kb_emu_new(const kb_world_params *p, int clock_mode, kb_emu **out);
void kb_emu_free(kb_emu *e);
kb_world *kb_emu_world(kb_emu *e);
/* The holding register table, KB_REG_MAP_SIZE registers (the frame's current view). */
const uint16_t *kb_emu_regs(const kb_emu *e);
/* A client writes registers [addr, addr+n): KB_ERANGE when they are not all writable
 * (nothing is changed then); KB_EINVAL for a dial value other than 0/90/180. Applies
 * control, run (a change starts a run), command, dials, safe position. */
int kb_emu_write(kb_emu *e, int addr, int n, const uint16_t *vals);
/* Take a measurement at the present time into the measurement block; is_exchange: it
 * answers a command exchange (counts run_sample). */
void kb_emu_measure(kb_emu *e, int is_exchange);
/* Advance the frame by dt: in lockstep one call per exchange, dt = 1/KB_FRAME_RATE_HZ,
 * the clock counts whole periods (no rounding drift); in real time dt is the elapsed
 * time since the last advance. */
int kb_emu_advance(kb_emu *e, double dt);
/* One complete lockstep exchange as a FC 0x17 does it: write the command block, measure
 * into meas (KB_REG_MEAS_COUNT registers), advance one period. */
int kb_emu_exchange(kb_emu *e, const uint16_t *cmd, uint16_t *meas);

#ifdef __cplusplus
}
#endif
#endif
