/* diag_synth.h — small in-test campaigns for the diagnose unit tests, recorded from the
 * emulator's own world (kb_world.h: servo, thesis Table 2 cylinder, the effects of the
 * effects table, sensor noise), so that a test hides an effect exactly as the frame
 * would and there is no second force generator to keep in step with the table.
 *
 * The command is a gait-like displacement (cosine ramps: stance flexion bump,
 * extension, a hold in the hyperextension zone, swing flexion, terminal extension),
 * held 0.5 s before and after `cycles` cycles; the world is driven as the frame drives
 * it (measure at t_i, command the next sample, step one frame period) and what a
 * recorder sees (time, command, measured position and force) goes into the kb_run. */
#ifndef DIAG_SYNTH_H
#define DIAG_SYNTH_H

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "kb_diagnose.h"
#include "kb_file.h"
#include "kb_model.h"
#include "kb_regmap.h"
#include "kb_world.h"

static inline double synth_cmd(double ph)
{
    /* cosine ramp from a to b over [p0, p1] */
#define RAMP(p0, p1, a, b) ((a) + ((b) - (a)) * 0.5 * (1 - cos(M_PI * (ph - (p0)) / ((p1) - (p0)))))
    if (ph < 0.15) return RAMP(0.0, 0.15, 2.5e-4, 7e-3);
    if (ph < 0.40) return RAMP(0.15, 0.40, 7e-3, 0.0);
    if (ph < 0.50) return 0.0;
    if (ph < 0.73) return RAMP(0.50, 0.73, 0.0, 2.3e-2);
    return RAMP(0.73, 1.0, 2.3e-2, 2.5e-4);
#undef RAMP
}

/* The clean world (Table 2, SPEC §4 switches, default servo, no effect) with sensor
 * noise of standard deviations noise_x [m] and noise_f [N], and a seed. */
static inline void synth_world(kb_world_params *p, double noise_x, double noise_f, unsigned long seed)
{
    kb_world_params_clean(p);
    p->noise_position = noise_x;
    p->noise_force = noise_f;
    p->seed = seed;
}

/* One run of `cycles` cycles at dial setting index g (F = 90 (g / 3), E = 90 (g % 3))
 * and a cadence; `run` numbers it for the world's noise (kb_world_start_run). */
static inline kb_run *synth_run_n(const kb_world_params *p, int g, const char *cadence, unsigned run, int cycles)
{
    double period = !strcmp(cadence, "slow") ? 1.382 : !strcmp(cadence, "fast") ? 0.975 : 1.1396;
    double rate = KB_FRAME_RATE_HZ, dt = 1 / rate, hold = 0.5;
    size_t n = (size_t)floor((2 * hold + cycles * period) * rate);
    int df = (g / 3) * 90, de = (g % 3) * 90;
    kb_world *w = NULL;
    kb_run *r;
    if (kb_world_new(p, &w))
        return NULL;
    if (!(r = kb_run_new(n, 0)) || kb_world_set_dials(w, df, de)) {
        kb_run_free(r);
        kb_world_free(w);
        return NULL;
    }
    kb_run_id(r->info.id, sizeof r->info.id, df, de, cadence);
    r->info.dial_flexion = df;
    r->info.dial_extension = de;
    snprintf(r->info.cadence, sizeof r->info.cadence, "%s", cadence);
    r->info.cycle_period_s = period;
    r->info.rate_hz = rate;
    r->info.cycles = cycles;
    snprintf(r->info.status, sizeof r->info.status, "complete");
    snprintf(r->info.started, sizeof r->info.started, "2026-12-13T00:00:00Z");
    kb_world_place(w, synth_cmd(0));
    kb_world_start_run(w, run);
    for (size_t i = 0; i < n; i++) {
        double t = (double)i * dt, tc = t - hold, tn = t + dt - hold;
        int cyc = tc >= 0 && tc < cycles * period ? (int)floor(tc / period) : -1;
        double ph = cyc >= 0 ? tc / period - cyc : 0;
        int cyn = tn >= 0 && tn < cycles * period ? (int)floor(tn / period) : -1;
        kb_world_state st;
        kb_world_get_state(w, &st);
        r->time[i] = st.t_run;
        r->position_cmd[i] = synth_cmd(ph);
        kb_world_measure(w, &r->position[i], &r->force[i]);
        r->cycle[i] = cyc;
        r->phase[i] = ph;
        r->flags[i] = 0;
        kb_world_command(w, synth_cmd(cyn >= 0 ? tn / period - cyn : 0));
        if (kb_world_step(w, dt)) {
            kb_run_free(r);
            r = NULL;
            break;
        }
    }
    kb_world_free(w);
    return r;
}

static inline kb_run *synth_run(const kb_world_params *p, int g, const char *cadence, unsigned run)
{
    return synth_run_n(p, g, cadence, run, 5);
}

/* ngroups dial settings x 3 cadences, runs numbered from 1. */
static inline size_t synth_campaign_n(int ngroups, const kb_world_params *p, int cycles, kb_run **runs)
{
    static const char *const cad[] = {"slow", "normal", "fast"};
    size_t k = 0;
    for (int g = 0; g < ngroups; g++)
        for (int c = 0; c < 3; c++, k++)
            runs[k] = synth_run_n(p, g, cad[c], (unsigned)k + 1, cycles);
    return k;
}

static inline size_t synth_campaign(int ngroups, const kb_world_params *p, kb_run **runs)
{
    return synth_campaign_n(ngroups, p, 5, runs);
}

#endif
