/* kneebench-moment — the knee moment a saved cylinder model produces along a knee-angle
 * trajectory (thesis Eq. 5.6, M = -F dbc/dalpha), and the 2-phase against 4-phase
 * comparison of thesis figure 14 (kneebench-moment(1)). */
#include <errno.h>
#include <getopt.h>
#include <gsl/gsl_errno.h>
#include <gsl/gsl_interp.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "kb_cli.h"
#include "kb_error.h"
#include "kb_file.h"
#include "kb_geometry.h"
#include "kb_identify.h"
#include "kb_log.h"
#include "kb_model.h"
#include "kb_names.h"
#include "kb_plot.h"
#include "kb_profile.h"
#include "kb_regmap.h"

#define MAXM 4

static void usage(FILE *out)
{
    fprintf(out,
            "usage: kneebench moment [OPTIONS] FILE.h5\n"
            "Knee moment from saved cylinder models (kneebench identify --save) along a knee-angle\n"
            "trajectory, M = -F dbc/dalpha (thesis Eq. 5.6); with two models, their comparison\n"
            "(thesis figure 14).\n\n"
            "  --model NAME      a saved model, /models/NAME (repeatable; default: 2phase and 4phase)\n"
            "  --setting FxxxExxx dial setting of the model (default F000E000, or the only one)\n"
            "  --angles CSV      knee-angle table: percent gait cycle, knee flexion [deg]\n"
            "                    (default: Winter's natural cadence, winter-natural-knee.csv)\n"
            "  --period S        cycle period [s] (default %.4g, normal cadence)\n"
            "  --cycles N        cycles simulated; the last one is reported (default 3: the latch\n"
            "                    starts at 0 and needs a cycle of history)\n"
            "  --modified        play the trajectory modified as for the load frame (SPEC §3:\n"
            "                    shifted into the hyperextension zone, floored, stance hold)\n"
            "  --rate HZ         sample rate (default " KB_FRAME_RATE_TEXT ")\n"
            "  --step PCT        table step in %% of the cycle (default 5)\n"
            "  --csv FILE        the full trajectory and moments as CSV\n"
            "  --plot FILE.png   angle (top) and moments (bottom), like thesis figure 14\n"
            "  -q, --quiet; -h, --help; --version\n\n"
            "Exit status: 0 ok, 1 failure, 2 usage, 3 bad input data. See kneebench-moment(1).\n",
            KB_PERIOD_NORMAL_S);
}

/* Winter's table; NULL when not found, and then *where says where it was looked for. */
static const char *find_winter(const char **where)
{
    static char path[4096];
    *where = path;
    return kb_cli_datafile("winter-natural-knee.csv", "profiles/data", path, sizeof path) == 0 ? path : NULL;
}

int main(int argc, char **argv)
{
    static const struct option lo[] = {{"model", required_argument, 0, 'm'},  {"setting", required_argument, 0, 's'},
                                       {"angles", required_argument, 0, 'a'}, {"period", required_argument, 0, 'P'},
                                       {"cycles", required_argument, 0, 'c'}, {"modified", no_argument, 0, 'M'},
                                       {"rate", required_argument, 0, 'r'},   {"step", required_argument, 0, 'S'},
                                       {"csv", required_argument, 0, 'C'},    {"plot", required_argument, 0, 'p'},
                                       {"quiet", no_argument, 0, 'q'},        {"help", no_argument, 0, 'h'},
                                       {"version", no_argument, 0, 'V'},      {0, 0, 0, 0}};
    const char *names[MAXM], *setting = NULL, *angles = NULL, *csv = NULL, *plot = NULL;
    int nnames = 0, cycles = 3, modified = 0, opt, rc;
    double period = KB_PERIOD_NORMAL_S, rate = KB_FRAME_RATE_HZ, step = 5;
    char *end;

    kb_log_init(argv[0], KB_LOG_INFO);
    while ((opt = getopt_long(argc, argv, "qh", lo, NULL)) != -1) {
        switch (opt) {
        case 'm':
            if (nnames == MAXM) {
                kb_err("--model: at most %d models", MAXM);
                return KB_EXIT_USAGE;
            }
            names[nnames++] = optarg;
            break;
        case 's': setting = optarg; break;
        case 'a': angles = optarg; break;
        case 'P':
            period = strtod(optarg, &end);
            if (*end || !(period > 0) || !isfinite(period)) {
                kb_err("--period: '%s' is not a positive time in seconds", optarg);
                return KB_EXIT_USAGE;
            }
            break;
        case 'c':
            cycles = (int)strtol(optarg, &end, 10);
            if (*end || cycles < 1 || cycles > 100) {
                kb_err("--cycles: '%s' is not 1..100", optarg);
                return KB_EXIT_USAGE;
            }
            break;
        case 'M': modified = 1; break;
        case 'r':
            rate = strtod(optarg, &end);
            if (*end || !(rate >= 10) || rate > 1e5) {
                kb_err("--rate: '%s' is not 10..100000 Hz", optarg);
                return KB_EXIT_USAGE;
            }
            break;
        case 'S':
            step = strtod(optarg, &end);
            if (*end || !(step > 0) || step > 100) {
                kb_err("--step: '%s' is not a percentage in (0, 100]", optarg);
                return KB_EXIT_USAGE;
            }
            break;
        case 'C': csv = optarg; break;
        case 'p': plot = optarg; break;
        case 'q': kb_log_set_level(KB_LOG_ERROR); break;
        case 'h': usage(stdout); return KB_EXIT_OK;
        case 'V': kb_cli_version(argv[0]); return KB_EXIT_OK;
        default: usage(stderr); return KB_EXIT_USAGE;
        }
    }
    if (optind != argc - 1) {
        kb_err("expected one campaign file with saved models");
        usage(stderr);
        return KB_EXIT_USAGE;
    }
    const char *path = argv[optind];
    int defaults = nnames == 0;
    if (defaults) {
        names[0] = "2phase";
        names[1] = "4phase";
        nnames = 2;
    }
    const char *where = NULL;
    if (!angles && !(angles = find_winter(&where))) {
        kb_err("cannot find winter-natural-knee.csv (looked in %s); give --angles", where);
        return KB_EXIT_USAGE;
    }

    kb_file *f = NULL;
    kb_geometry g;
    kb_saved_model sm[MAXM];
    const char *mname[MAXM];
    int nm = 0;
    if ((rc = kb_file_open(path, 0, &f)) || (rc = kb_file_geometry(f, &g))) {
        kb_err("%s", kb_strerror(rc));
        kb_file_close(f);
        return kb_exit_code(rc);
    }
    if (kb_file_live(f))
        kb_warn("%s", kb_file_live(f));
    for (int k = 0; k < nnames; k++) {
        const char *st = setting;
        rc = kb_saved_model_read(f, names[k], st ? st : "F000E000", &sm[nm]);
        if (rc == KB_ENOENT && !st)
            rc = kb_saved_model_read(f, names[k], NULL, &sm[nm]);
        if (rc == KB_ENOENT && defaults)
            continue; /* the default pair: use whichever is saved */
        if (rc) {
            kb_err("%s: %s", path, kb_strerror(rc));
            kb_file_close(f);
            return kb_exit_code(rc);
        }
        mname[nm++] = names[k];
    }
    kb_file_close(f);
    if (nm == 0) {
        kb_err("%s: no saved 2phase or 4phase model under /models; run kneebench identify --save %s", path, path);
        return KB_EXIT_DATA;
    }

    /* The trajectory: angle table -> periodic monotone spline (or the SPEC §3 modified
     * profile), sampled over `cycles` cycles; velocity from the spline's derivative. */
    kb_angle_table *tab = NULL;
    if ((rc = kb_angle_table_read(angles, &tab))) {
        kb_err("%s", kb_strerror(rc));
        return kb_exit_code(rc);
    }
    /* A whole number of samples per cycle (the rate adjusted by < 0.5 sample per
     * cycle) so every cycle samples the same phases. */
    size_t per = (size_t)llround(period * rate), n = per * (size_t)cycles;
    double *t = malloc(sizeof(double) * n), *th = malloc(sizeof(double) * n), *x = malloc(sizeof(double) * n),
           *v = malloc(sizeof(double) * n), *pct = malloc(sizeof(double) * n), *W = malloc(sizeof(double) * n * 4),
           *F[MAXM], *M[MAXM];
    for (int k = 0; k < nm; k++) {
        F[k] = malloc(sizeof(double) * n);
        M[k] = malloc(sizeof(double) * n);
        if (!F[k] || !M[k])
            return KB_EXIT_FAIL;
    }
    if (!t || !th || !x || !v || !pct || !W)
        return KB_EXIT_FAIL;
    if (modified) {
        kb_profile_settings ps = kb_profile_default();
        kb_profile *pr = NULL;
        ps.geom = g;
        ps.rate_hz = rate;
        if ((rc = kb_profile_build(tab, "normal", period, &ps, &pr))) {
            kb_err("%s", kb_strerror(rc));
            return kb_exit_code(rc);
        }
        for (size_t i = 0; i < n; i++) {
            double ph = (double)(i % per) / (double)per;
            t[i] = (double)i * period / (double)per;
            pct[i] = 100 * ph;
            x[i] = kb_profile_x_at(pr, ph);
            v[i] = kb_profile_dx_at(pr, ph) / period;
            if (kb_geometry_theta(&g, x[i], &th[i]) != KB_OK)
                th[i] = NAN;
        }
        kb_profile_free(pr);
    } else {
        /* Wrap the table one cycle either side so the spline is periodic on [0, 100]. */
        size_t m = 3 * (tab->n - 1) + 1, k = 0;
        double *kp = malloc(sizeof(double) * m), *kd = malloc(sizeof(double) * m);
        if (!kp || !kd)
            return KB_EXIT_FAIL;
        for (int w = -1; w <= 1; w++)
            for (size_t i = (w == -1 ? 0 : 1); i < tab->n; i++) {
                kp[k] = tab->pct[i] + 100.0 * w;
                kd[k] = i == tab->n - 1 ? tab->deg[0] : tab->deg[i];
                k++;
            }
        gsl_set_error_handler_off();
        gsl_interp *it = gsl_interp_alloc(gsl_interp_steffen, k);
        gsl_interp_accel *acc = gsl_interp_accel_alloc();
        if (!it || !acc || gsl_interp_init(it, kp, kd, k)) {
            kb_err("%s: cannot interpolate the angle table", angles);
            return KB_EXIT_DATA;
        }
        for (size_t i = 0; i < n; i++) {
            double ph = (double)(i % per) / (double)per, deg = gsl_interp_eval(it, kp, kd, 100 * ph, acc),
                   ddeg = gsl_interp_eval_deriv(it, kp, kd, 100 * ph, acc); /* deg per % */
            t[i] = (double)i * period / (double)per;
            pct[i] = 100 * ph;
            th[i] = deg * M_PI / 180;
            x[i] = kb_geometry_x(&g, th[i]);
            v[i] = kb_geometry_dx_dtheta(&g, th[i]) * ddeg * M_PI / 180 * 100 / period;
        }
        gsl_interp_free(it);
        gsl_interp_accel_free(acc);
        free(kp);
        free(kd);
    }
    for (int k = 0; k < nm; k++) {
        if ((rc = kb_model_weights(sm[k].kind, &sm[k].sw, n, t, x, v, W, NULL))) {
            kb_err("model %s: %s", mname[k], kb_strerror(rc));
            return kb_exit_code(rc);
        }
        kb_model_force(sm[k].kind, n, W, x, v, sm[k].coef, F[k]);
        for (size_t i = 0; i < n; i++)
            M[k][i] = kb_geometry_moment(&g, th[i], F[k][i]); /* Eq. 5.6 */
    }

    /* Report the last cycle. */
    size_t i0 = n - per;
    printf("Knee moment from the cylinder force, M = -F dbc/dalpha (thesis Eq. 5.6); geometry ac %.4g m, ab %.4g m\n",
           g.ac, g.ab);
    printf("Trajectory: %s%s, period %.4g s, cycle %d of %d at %.4g Hz\n", kb_tty(angles),
           modified ? " (modified, SPEC §3)" : "", period, cycles, cycles, rate);
    for (int k = 0; k < nm; k++) {
        double mn = INFINITY, mx = -INFINITY, ss = 0;
        for (size_t i = i0; i < n; i++) {
            mn = fmin(mn, M[k][i]);
            mx = fmax(mx, M[k][i]);
            ss += M[k][i] * M[k][i];
        }
        printf("model /models/%s (%s, F%dE%d): moment %.2f .. %.2f N*m, RMS %.2f N*m\n", mname[k], kb_model_name(sm[k].kind),
               sm[k].dial_flexion, sm[k].dial_extension, mn, mx, sqrt(ss / (double)per));
    }
    if (nm >= 2) {
        double ss = 0, mx = 0, ref = 0;
        size_t at = i0;
        for (size_t i = i0; i < n; i++) {
            double d = M[1][i] - M[0][i];
            ss += d * d;
            ref += M[1][i] * M[1][i];
            if (fabs(d) > mx) {
                mx = fabs(d);
                at = i;
            }
        }
        printf("%s against %s: RMS difference %.2f N*m (%.1f %% of the RMS moment), largest %.2f N*m at %.0f %% of "
               "the cycle\n",
               mname[0], mname[1], sqrt(ss / (double)per), ref > 0 ? 100 * sqrt(ss / ref) : 0.0, mx, pct[at]);
    }
    printf("\n%8s %10s", "cycle_%", "knee_deg");
    for (int k = 0; k < nm; k++)
        printf(" %14s", mname[k]);
    printf("   (moment, N*m)\n");
    for (double p = 0; p < 100 - 1e-9; p += step) {
        size_t i = i0 + (size_t)llround(p / 100 * (double)per);
        if (i >= n)
            break;
        printf("%8.1f %10.2f", pct[i], th[i] * 180 / M_PI);
        for (int k = 0; k < nm; k++)
            printf(" %14.3f", M[k][i]);
        printf("\n");
    }

    rc = KB_OK;
    if (csv) {
        FILE *fp = fopen(csv, "w");
        if (!fp) {
            kb_err("%s: cannot write: %s", csv, strerror(errno));
            return KB_EXIT_FAIL;
        }
        /* the comment line stays one "#" cell whatever the paths hold (kb_esc_csv_comment) */
        char *ep = kb_esc_dup(kb_esc_csv_comment, path), *ea = kb_esc_dup(kb_esc_csv_comment, angles);
        fprintf(fp, "# kneebench moment: %s; trajectory %s\ntime_s,cycle_pct,knee_deg,position_m,velocity_m_per_s",
                ep ? ep : "?", ea ? ea : "?");
        free(ep);
        free(ea);
        for (int k = 0; k < nm; k++)
            fprintf(fp, ",force_%s_N,moment_%s_Nm", mname[k], mname[k]);
        fprintf(fp, "\n");
        for (size_t i = 0; i < n; i++) {
            fprintf(fp, "%.9f,%.6f,%.9f,%.12g,%.12g", t[i], pct[i], th[i] * 180 / M_PI, x[i], v[i]);
            for (int k = 0; k < nm; k++)
                fprintf(fp, ",%.12g,%.12g", F[k][i], M[k][i]);
            fprintf(fp, "\n");
        }
        if (fclose(fp)) {
            kb_err("%s: write failed: %s", csv, strerror(errno));
            return KB_EXIT_FAIL;
        }
    }
    if (plot) {
        kb_plot *pl = NULL;
        double *deg = malloc(sizeof(double) * per);
        if (!deg)
            return KB_EXIT_FAIL;
        for (size_t i = 0; i < per; i++)
            deg[i] = th[i0 + i] * 180 / M_PI;
        rc = kb_plot_new(2, 1, 1000, 800, &pl);
        if (!rc) {
            kb_plot_title(pl, "Knee moment from the cylinder models (cf. thesis figure 14)");
            kb_plot_panel(pl, 0, "knee joint angle", "gait cycle [%]", "knee flexion [deg]");
            kb_plot_series(pl, 0, NULL, per, pct + i0, deg, &(kb_plot_style){.color = 0, .width = 2});
            kb_plot_panel(pl, 1, "knee moment, M = -F dbc/dalpha", "gait cycle [%]", "knee moment [N*m]");
            for (int k = 0; k < nm; k++) {
                char label[64];
                snprintf(label, sizeof label, "%s model", mname[k]);
                kb_plot_series(pl, 1, label, per, pct + i0, M[k] + i0,
                               &(kb_plot_style){.color = k == 0 ? 1 : 2,
                                                .line = k == 0 ? KB_LINE_SOLID : KB_LINE_DASHED, .width = 2});
            }
            rc = kb_plot_write(pl, plot);
        }
        kb_plot_free(pl);
        free(deg);
        if (rc) {
            kb_err("--plot: %s", kb_strerror(rc));
            return kb_exit_code(rc);
        }
    }
    kb_angle_table_free(tab);
    free(t), free(th), free(x), free(v), free(pct), free(W);
    for (int k = 0; k < nm; k++)
        free(F[k]), free(M[k]);
    return KB_EXIT_OK;
}
