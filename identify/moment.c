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

/* What the command line asks for. */
typedef struct moment_args {
    const char *names[MAXM], *setting, *angles, *csv, *plot, *path;
    int nnames, cycles, modified, defaults;
    double period, rate, step;
} moment_args;

/* The saved models to play, and the force and moment each gives along the trajectory. */
typedef struct moment_models {
    kb_geometry g;
    kb_saved_model sm[MAXM];
    const char *mname[MAXM];
    int nm;
    double *F[MAXM], *M[MAXM];
} moment_models;

/* The knee trajectory sampled over the cycles: time, cycle %, angle, position,
 * velocity, and the models' phase weights (4 per sample). */
typedef struct trajectory {
    size_t per, n; /* samples per cycle, in all */
    double *t, *th, *x, *v, *pct, *W;
} trajectory;

/* Options into *a: -1 to go on, else the exit code (help, version, usage error). */
static int parse_args(int argc, char **argv, moment_args *a)
{
    static const struct option lo[] = {{"model", required_argument, 0, 'm'},  {"setting", required_argument, 0, 's'},
                                       {"angles", required_argument, 0, 'a'}, {"period", required_argument, 0, 'P'},
                                       {"cycles", required_argument, 0, 'c'}, {"modified", no_argument, 0, 'M'},
                                       {"rate", required_argument, 0, 'r'},   {"step", required_argument, 0, 'S'},
                                       {"csv", required_argument, 0, 'C'},    {"plot", required_argument, 0, 'p'},
                                       {"quiet", no_argument, 0, 'q'},        {"help", no_argument, 0, 'h'},
                                       {"version", no_argument, 0, 'V'},      {0, 0, 0, 0}};
    int opt;
    char *end;
    *a = (moment_args){.cycles = 3, .period = KB_PERIOD_NORMAL_S, .rate = KB_FRAME_RATE_HZ, .step = 5};
    while ((opt = getopt_long(argc, argv, "qh", lo, NULL)) != -1) {
        switch (opt) {
        case 'm':
            if (a->nnames == MAXM) {
                kb_err("--model: at most %d models", MAXM);
                return KB_EXIT_USAGE;
            }
            a->names[a->nnames++] = optarg;
            break;
        case 's': a->setting = optarg; break;
        case 'a': a->angles = optarg; break;
        case 'P':
            a->period = strtod(optarg, &end);
            if (*end || !(a->period > 0) || !isfinite(a->period)) {
                kb_err("--period: '%s' is not a positive time in seconds", optarg);
                return KB_EXIT_USAGE;
            }
            break;
        case 'c':
            a->cycles = (int)strtol(optarg, &end, 10);
            if (*end || a->cycles < 1 || a->cycles > 100) {
                kb_err("--cycles: '%s' is not 1..100", optarg);
                return KB_EXIT_USAGE;
            }
            break;
        case 'M': a->modified = 1; break;
        case 'r':
            a->rate = strtod(optarg, &end);
            if (*end || !(a->rate >= 10) || a->rate > 1e5) {
                kb_err("--rate: '%s' is not 10..100000 Hz", optarg);
                return KB_EXIT_USAGE;
            }
            break;
        case 'S':
            a->step = strtod(optarg, &end);
            if (*end || !(a->step > 0) || a->step > 100) {
                kb_err("--step: '%s' is not a percentage in (0, 100]", optarg);
                return KB_EXIT_USAGE;
            }
            break;
        case 'C': a->csv = optarg; break;
        case 'p': a->plot = optarg; break;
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
    a->path = argv[optind];
    a->defaults = a->nnames == 0;
    if (a->defaults) {
        a->names[0] = "2phase";
        a->names[1] = "4phase";
        a->nnames = 2;
    }
    const char *where = NULL;
    if (!a->angles && !(a->angles = find_winter(&where))) {
        kb_err("cannot find winter-natural-knee.csv (looked in %s); give --angles", where);
        return KB_EXIT_USAGE;
    }
    return -1;
}

/* The geometry and the saved models of the campaign file: -1 when read, else the exit
 * code. Of the default pair, whichever is saved. */
static int read_models(const moment_args *a, moment_models *m)
{
    kb_file *f = NULL;
    int rc;
    if ((rc = kb_file_open(a->path, 0, &f)) || (rc = kb_file_geometry(f, &m->g))) {
        kb_err("%s", kb_strerror(rc));
        kb_file_close(f);
        return kb_exit_code(rc);
    }
    if (kb_file_live(f))
        kb_warn("%s", kb_file_live(f));
    for (int k = 0; k < a->nnames; k++) {
        const char *st = a->setting;
        rc = kb_saved_model_read(f, a->names[k], st ? st : "F000E000", &m->sm[m->nm]);
        if (rc == KB_ENOENT && !st)
            rc = kb_saved_model_read(f, a->names[k], NULL, &m->sm[m->nm]);
        if (rc == KB_ENOENT && a->defaults)
            continue;
        if (rc) {
            kb_err("%s: %s", a->path, kb_strerror(rc));
            kb_file_close(f);
            return kb_exit_code(rc);
        }
        m->mname[m->nm++] = a->names[k];
    }
    kb_file_close(f);
    if (m->nm == 0) {
        kb_err("%s: no saved 2phase or 4phase model under /models; run kneebench identify --save %s", a->path, a->path);
        return KB_EXIT_DATA;
    }
    return -1;
}

/* The buffers of the trajectory and the models' series. A whole number of samples per
 * cycle (the rate adjusted by < 0.5 sample per cycle) so every cycle samples the same
 * phases. 0 when out of memory. */
static int alloc_series(const moment_args *a, moment_models *m, trajectory *tr)
{
    size_t n;
    tr->per = (size_t)llround(a->period * a->rate);
    tr->n = n = tr->per * (size_t)a->cycles;
    tr->t = malloc(sizeof(double) * n), tr->th = malloc(sizeof(double) * n), tr->x = malloc(sizeof(double) * n);
    tr->v = malloc(sizeof(double) * n), tr->pct = malloc(sizeof(double) * n), tr->W = malloc(sizeof(double) * n * 4);
    for (int k = 0; k < m->nm; k++) {
        m->F[k] = malloc(sizeof(double) * n);
        m->M[k] = malloc(sizeof(double) * n);
        if (!m->F[k] || !m->M[k])
            return 0;
    }
    return tr->t && tr->th && tr->x && tr->v && tr->pct && tr->W;
}

/* The SPEC §3 profile as the load frame plays it: -1 when sampled, else the exit code. */
static int sample_modified(const moment_args *a, const kb_geometry *g, const kb_angle_table *tab, trajectory *tr)
{
    kb_profile_settings ps = kb_profile_default();
    kb_profile *pr = NULL;
    int rc;
    ps.geom = *g;
    ps.rate_hz = a->rate;
    if ((rc = kb_profile_build(tab, "normal", a->period, &ps, &pr))) {
        kb_err("%s", kb_strerror(rc));
        return kb_exit_code(rc);
    }
    for (size_t i = 0; i < tr->n; i++) {
        double ph = (double)(i % tr->per) / (double)tr->per;
        tr->t[i] = (double)i * a->period / (double)tr->per;
        tr->pct[i] = 100 * ph;
        tr->x[i] = kb_profile_x_at(pr, ph);
        tr->v[i] = kb_profile_dx_at(pr, ph) / a->period;
        if (kb_geometry_theta(g, tr->x[i], &tr->th[i]) != KB_OK)
            tr->th[i] = NAN;
    }
    kb_profile_free(pr);
    return -1;
}

/* The angle table as it is, through a periodic monotone spline; velocity from the
 * spline's derivative. -1 when sampled, else the exit code. */
static int sample_table(const moment_args *a, const kb_geometry *g, const kb_angle_table *tab, trajectory *tr)
{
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
        kb_err("%s: cannot interpolate the angle table", a->angles);
        return KB_EXIT_DATA;
    }
    for (size_t i = 0; i < tr->n; i++) {
        double ph = (double)(i % tr->per) / (double)tr->per, deg = gsl_interp_eval(it, kp, kd, 100 * ph, acc),
               ddeg = gsl_interp_eval_deriv(it, kp, kd, 100 * ph, acc); /* deg per % */
        tr->t[i] = (double)i * a->period / (double)tr->per;
        tr->pct[i] = 100 * ph;
        tr->th[i] = deg * M_PI / 180;
        tr->x[i] = kb_geometry_x(g, tr->th[i]);
        tr->v[i] = kb_geometry_dx_dtheta(g, tr->th[i]) * ddeg * M_PI / 180 * 100 / a->period;
    }
    gsl_interp_free(it);
    gsl_interp_accel_free(acc);
    free(kp);
    free(kd);
    return -1;
}

/* Each model's force along the trajectory and the knee moment it makes (Eq. 5.6): -1
 * when done, else the exit code. */
static int play_models(moment_models *m, const trajectory *tr)
{
    int rc;
    for (int k = 0; k < m->nm; k++) {
        if ((rc = kb_model_weights(m->sm[k].kind, &m->sm[k].sw, tr->n, tr->t, tr->x, tr->v, tr->W, NULL))) {
            kb_err("model %s: %s", m->mname[k], kb_strerror(rc));
            return kb_exit_code(rc);
        }
        kb_model_force(m->sm[k].kind, tr->n, tr->W, tr->x, tr->v, m->sm[k].coef, m->F[k]);
        for (size_t i = 0; i < tr->n; i++)
            m->M[k][i] = kb_geometry_moment(&m->g, tr->th[i], m->F[k][i]); /* Eq. 5.6 */
    }
    return -1;
}

/* The summary of the last cycle on stdout: per model its moment range and RMS, the
 * first two compared, and the table every `step` % of the cycle. */
static void print_report(const moment_args *a, const moment_models *m, const trajectory *tr)
{
    size_t n = tr->n, per = tr->per, i0 = n - per;
    printf("Knee moment from the cylinder force, M = -F dbc/dalpha (thesis Eq. 5.6); geometry ac %.4g m, ab %.4g m\n",
           m->g.ac, m->g.ab);
    printf("Trajectory: %s%s, period %.4g s, cycle %d of %d at %.4g Hz\n", kb_tty(a->angles),
           a->modified ? " (modified, SPEC §3)" : "", a->period, a->cycles, a->cycles, a->rate);
    for (int k = 0; k < m->nm; k++) {
        double mn = INFINITY, mx = -INFINITY, ss = 0;
        for (size_t i = i0; i < n; i++) {
            mn = fmin(mn, m->M[k][i]);
            mx = fmax(mx, m->M[k][i]);
            ss += m->M[k][i] * m->M[k][i];
        }
        printf("model /models/%s (%s, F%dE%d): moment %.2f .. %.2f N*m, RMS %.2f N*m\n", m->mname[k],
               kb_model_name(m->sm[k].kind), m->sm[k].dial_flexion, m->sm[k].dial_extension, mn, mx,
               sqrt(ss / (double)per));
    }
    if (m->nm >= 2) {
        double ss = 0, mx = 0, ref = 0;
        size_t at = i0;
        for (size_t i = i0; i < n; i++) {
            double d = m->M[1][i] - m->M[0][i];
            ss += d * d;
            ref += m->M[1][i] * m->M[1][i];
            if (fabs(d) > mx) {
                mx = fabs(d);
                at = i;
            }
        }
        printf("%s against %s: RMS difference %.2f N*m (%.1f %% of the RMS moment), largest %.2f N*m at %.0f %% of "
               "the cycle\n",
               m->mname[0], m->mname[1], sqrt(ss / (double)per), ref > 0 ? 100 * sqrt(ss / ref) : 0.0, mx, tr->pct[at]);
    }
    printf("\n%8s %10s", "cycle_%", "knee_deg");
    for (int k = 0; k < m->nm; k++)
        printf(" %14s", m->mname[k]);
    printf("   (moment, N*m)\n");
    for (double p = 0; p < 100 - 1e-9; p += a->step) {
        size_t i = i0 + (size_t)llround(p / 100 * (double)per);
        if (i >= n)
            break;
        printf("%8.1f %10.2f", tr->pct[i], tr->th[i] * 180 / M_PI);
        for (int k = 0; k < m->nm; k++)
            printf(" %14.3f", m->M[k][i]);
        printf("\n");
    }
}

/* The whole trajectory and every model's force and moment as CSV: -1 when written,
 * else the exit code. */
static int write_csv(const moment_args *a, const moment_models *m, const trajectory *tr)
{
    FILE *fp = fopen(a->csv, "w");
    if (!fp) {
        kb_err("%s: cannot write: %s", a->csv, strerror(errno));
        return KB_EXIT_FAIL;
    }
    /* the comment line stays one "#" cell whatever the paths hold (kb_esc_csv_comment) */
    char *ep = kb_esc_dup(kb_esc_csv_comment, a->path), *ea = kb_esc_dup(kb_esc_csv_comment, a->angles);
    fprintf(fp, "# kneebench moment: %s; trajectory %s\ntime_s,cycle_pct,knee_deg,position_m,velocity_m_per_s",
            ep ? ep : "?", ea ? ea : "?");
    free(ep);
    free(ea);
    for (int k = 0; k < m->nm; k++)
        fprintf(fp, ",force_%s_N,moment_%s_Nm", m->mname[k], m->mname[k]);
    fprintf(fp, "\n");
    for (size_t i = 0; i < tr->n; i++) {
        fprintf(fp, "%.9f,%.6f,%.9f,%.12g,%.12g", tr->t[i], tr->pct[i], tr->th[i] * 180 / M_PI, tr->x[i], tr->v[i]);
        for (int k = 0; k < m->nm; k++)
            fprintf(fp, ",%.12g,%.12g", m->F[k][i], m->M[k][i]);
        fprintf(fp, "\n");
    }
    if (fclose(fp)) {
        kb_err("%s: write failed: %s", a->csv, strerror(errno));
        return KB_EXIT_FAIL;
    }
    return -1;
}

/* The last cycle's angle (top) and moments (bottom), like thesis figure 14: -1 when
 * written, else the exit code. */
static int write_plot(const moment_args *a, const moment_models *m, const trajectory *tr)
{
    size_t per = tr->per, i0 = tr->n - per;
    kb_plot *pl = NULL;
    double *deg = malloc(sizeof(double) * per);
    int rc;
    if (!deg)
        return KB_EXIT_FAIL;
    for (size_t i = 0; i < per; i++)
        deg[i] = tr->th[i0 + i] * 180 / M_PI;
    rc = kb_plot_new(2, 1, 1000, 800, &pl);
    if (!rc) {
        kb_plot_title(pl, "Knee moment from the cylinder models (cf. thesis figure 14)");
        kb_plot_panel(pl, 0, "knee joint angle", "gait cycle [%]", "knee flexion [deg]");
        kb_plot_series(pl, 0, NULL, per, tr->pct + i0, deg, &(kb_plot_style){.color = 0, .width = 2});
        kb_plot_panel(pl, 1, "knee moment, M = -F dbc/dalpha", "gait cycle [%]", "knee moment [N*m]");
        for (int k = 0; k < m->nm; k++) {
            char label[64];
            snprintf(label, sizeof label, "%s model", m->mname[k]);
            kb_plot_series(
                pl, 1, label, per, tr->pct + i0, m->M[k] + i0,
                &(kb_plot_style){.color = k == 0 ? 1 : 2, .line = k == 0 ? KB_LINE_SOLID : KB_LINE_DASHED, .width = 2});
        }
        rc = kb_plot_write(pl, a->plot);
    }
    kb_plot_free(pl);
    free(deg);
    if (rc) {
        kb_err("--plot: %s", kb_strerror(rc));
        return kb_exit_code(rc);
    }
    return -1;
}

static void free_series(moment_models *m, trajectory *tr)
{
    free(tr->t), free(tr->th), free(tr->x), free(tr->v), free(tr->pct), free(tr->W);
    for (int k = 0; k < m->nm; k++)
        free(m->F[k]), free(m->M[k]);
}

/* Each step returns -1 to go on, else the exit code (what failed is logged). */
int main(int argc, char **argv)
{
    moment_args a;
    moment_models m = {0};
    trajectory tr = {0};
    kb_angle_table *tab = NULL;
    int rc;

    kb_log_init(argv[0], KB_LOG_INFO);
    if ((rc = parse_args(argc, argv, &a)) >= 0 || (rc = read_models(&a, &m)) >= 0)
        return rc;
    if ((rc = kb_angle_table_read(a.angles, &tab))) {
        kb_err("%s", kb_strerror(rc));
        return kb_exit_code(rc);
    }
    if (!alloc_series(&a, &m, &tr))
        return KB_EXIT_FAIL;
    rc = a.modified ? sample_modified(&a, &m.g, tab, &tr) : sample_table(&a, &m.g, tab, &tr);
    if (rc >= 0 || (rc = play_models(&m, &tr)) >= 0)
        return rc;
    print_report(&a, &m, &tr);
    if ((a.csv && (rc = write_csv(&a, &m, &tr)) >= 0) || (a.plot && (rc = write_plot(&a, &m, &tr)) >= 0))
        return rc;
    kb_angle_table_free(tab);
    free_series(&m, &tr);
    return KB_EXIT_OK;
}
