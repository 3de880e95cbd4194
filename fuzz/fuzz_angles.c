/* fuzz_angles.c — the angle-table parser (kb_angle_table_read, kneebench profile's
 * input), and, for every table it accepts, the profile built from it with the default
 * settings for all three cadences: a table the parser lets through must never break
 * the profile code (bad shapes are errors, not crashes or non-finite commands).
 * Seeds: the project's Winter table and small variants (fuzz/corpus/angles). */
#include "kb_fuzz.h"

#include "kb_error.h"
#include "kb_profile.h"

#include <math.h>

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    kb_fuzz_tmp_init("kb-fuzz-angles", ".csv");
    return 0;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    kb_angle_table *t = NULL;
    if (kb_fuzz_tmp_write(data, size) < 0)
        return 0;
    if (kb_angle_table_read(kb_fuzz_path, &t) != KB_OK) {
        KB_FUZZ_ASSERT(t == NULL);
        return 0;
    }
    /* What the header promises of an accepted table. */
    KB_FUZZ_ASSERT(t && t->n >= 8 && t->pct && t->deg && t->line);
    KB_FUZZ_ASSERT(t->pct[0] == 0 && t->pct[t->n - 1] == 100);
    for (size_t i = 0; i < t->n; i++) {
        KB_FUZZ_ASSERT(isfinite(t->pct[i]) && isfinite(t->deg[i]));
        KB_FUZZ_ASSERT(t->deg[i] >= KB_ANGLE_MIN_DEG && t->deg[i] <= KB_ANGLE_MAX_DEG);
        KB_FUZZ_ASSERT(i == 0 || t->pct[i] > t->pct[i - 1]);
    }
    KB_FUZZ_ASSERT(memchr(t->source, 0, sizeof t->source));

    kb_profile_settings s = kb_profile_default();
    s.cycles = 1; /* keeps each input fast; the shape code is the same for 5 */
    static const struct { const char *cad; double T; } cads[] = {
        {"slow", KB_PERIOD_SLOW_S}, {"normal", KB_PERIOD_NORMAL_S}, {"fast", KB_PERIOD_FAST_S}};
    for (int c = 0; c < 3; c++) {
        kb_profile *p = NULL;
        if (kb_profile_build(t, cads[c].cad, cads[c].T, &s, &p) != KB_OK) {
            KB_FUZZ_ASSERT(p == NULL);
            continue;
        }
        KB_FUZZ_ASSERT(p && p->n > 0 && p->time && p->x && p->phase && p->cycle);
        for (size_t i = 0; i < p->n; i++) {
            KB_FUZZ_ASSERT(isfinite(p->x[i]) && isfinite(p->time[i]));
            KB_FUZZ_ASSERT(p->phase[i] >= 0 && p->phase[i] <= 1);
            KB_FUZZ_ASSERT(p->cycle[i] >= -1 && p->cycle[i] < s.cycles);
        }
        KB_FUZZ_ASSERT(isfinite(p->stroke_m) && p->stroke_m >= 0);
        KB_FUZZ_ASSERT(isfinite(kb_profile_x_at(p, 0.37)) && isfinite(kb_profile_dx_at(p, 0.37)));
        kb_profile_free(p);
    }
    kb_angle_table_free(t);
    return 0;
}
