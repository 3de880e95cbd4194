/* fuzz_config.c — the daemon's config parser (kb_config_read, libconfig syntax) and the
 * combined check (kb_config_check). An accepted file must leave every string field
 * terminated, every number finite and the run list within its bounds; a rejected one
 * must not crash. Seeds: acquisition/kneebenchd.conf.example and small variants. */
#include "kb_fuzz.h"

#include "kb_config.h"
#include "kb_error.h"

#include <math.h>

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    kb_fuzz_tmp_init("kb-fuzz-config", ".conf");
    return 0;
}

#define TERMINATED(f) KB_FUZZ_ASSERT(memchr(c.f, 0, sizeof c.f) != NULL)

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    kb_config c;
    if (kb_fuzz_tmp_write(data, size) < 0)
        return 0;
    kb_config_defaults(&c);
    int rc = kb_config_read(kb_fuzz_path, &c);
    /* Even after an error the struct must stay a valid config (the daemon prints it). */
    TERMINATED(frame_address);
    TERMINATED(plan);
    TERMINATED(output);
    TERMINATED(log_file);
    TERMINATED(log_level);
    TERMINATED(pid_file);
    TERMINATED(run_dir);
    KB_FUZZ_ASSERT(c.nruns <= KB_CONFIG_MAX_RUNS);
    for (size_t i = 0; i < c.nruns; i++)
        KB_FUZZ_ASSERT(memchr(c.runs[i], 0, sizeof c.runs[i]) != NULL);
    if (rc == KB_OK && kb_config_check(&c) == KB_OK) {
        double v[] = {c.frame_timeout_s, c.safe_position_m, c.rate_hz, c.force_max_n, c.position_min_m,
                      c.position_max_m, c.tracking_error_max_m, c.stroke_min_m, c.stroke_max_m,
                      c.velocity_max_m_s, c.approach_velocity_m_s, c.flush_interval_s, c.settle_s,
                      c.reconnect_initial_s, c.reconnect_max_s, c.reconnect_give_up_s};
        for (size_t i = 0; i < sizeof v / sizeof v[0]; i++)
            KB_FUZZ_ASSERT(isfinite(v[i]));
        KB_FUZZ_ASSERT(c.rate_hz > 0 && c.flush_interval_s > 0);
        KB_FUZZ_ASSERT(c.frame_port >= 0 && c.frame_port <= 65535);
    }
    return 0;
}
