/* kneebench-identify — fit the 2-phase and 4-phase models per dial setting and print
 * the thesis's Tables 1–4 (SPEC §4; kneebench-identify(1)). */
#include <errno.h>
#include <getopt.h>
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "kb_cli.h"
#include "kb_error.h"
#include "kb_file.h"
#include "kb_identify.h"
#include "kb_log.h"
#include "kb_names.h"
#include "kb_plot.h"
#include "kb_prov.h"
#include "kb_thesis.h"

enum { FMT_TEXT, FMT_CSV, FMT_JSON };

static void usage(FILE *out)
{
    fprintf(out,
            "usage: kneebench identify [OPTIONS] FILE.h5\n"
            "Fit the cylinder models per dial setting (normal cadence, gait cycle 2) and print\n"
            "thesis Tables 1-4: coefficients, and ME/RMSE/R2 per dial setting and cadence.\n\n"
            "  --model M          both (default: 2phase and 4phase), 2phase, 4phase, linear\n"
            "  --fit-cadence C    cadence to fit on (default normal); the others validate\n"
            "  --cycles one|all   one gait cycle (--fit-cycle, default 2; the thesis) or all\n"
            "  --fit-cycle N      the cycle index used with --cycles one (default 2)\n"
            "  --switch PRESET    switch constants: spec (default) or thesis\n"
            "  --v0 V --x0 X --x-hy X --k-set K --k-reset K   override single constants (SI)\n"
            "  --sg-order N       Savitzky-Golay degree for the velocity (default %d)\n"
            "  --sg-half-window M samples either side (default %d)\n"
            "  --format F         text (default), csv, json\n"
            "  --compare-thesis   show the thesis's own Tables 3-4 beside ours (text)\n"
            "  --save             write the models into FILE under /models/<model>\n"
            "  --save-prefix P    ... under /models/<P><model> instead\n"
            "  --plot DIR         measured against predicted force per dial setting, DIR/FxxxExxx.png\n"
            "  -q, --quiet        only errors on stderr\n"
            "  -h, --help         this text;  --version  the version\n\n"
            "Exit status: 0 ok, 1 failure, 2 usage, 3 bad input data. See kneebench-identify(1).\n",
            KB_SG_ORDER_DEFAULT, KB_SG_HALF_WINDOW_DEFAULT);
}

static int parse_double(const char *s, double *out)
{
    char *end;
    errno = 0;
    *out = strtod(s, &end);
    return errno || end == s || *end || !isfinite(*out) ? -1 : 0;
}

static int parse_int(const char *s, int *out)
{
    char *end;
    long v;
    errno = 0;
    v = strtol(s, &end, 10);
    if (errno || end == s || *end || v < -1000000 || v > 1000000)
        return -1;
    *out = (int)v;
    return 0;
}

/* Numbers as the thesis prints them: two decimals; NaN (a coefficient outside the
 * numerical rank) as "n/a". */
static void fmt_num(char *buf, size_t len, double v, int prec)
{
    if (!isfinite(v))
        snprintf(buf, len, "n/a");
    else
        snprintf(buf, len, "%.*f", prec, v);
}

static const char *table_title_coef(kb_model_kind k)
{
    switch (k) {
    case KB_MODEL_2PHASE: return "Table 1: Identified parameters of the 2-phase model";
    case KB_MODEL_4PHASE: return "Table 2: Identified parameters of the 4-phase model";
    default: return "Identified parameters of the linear model";
    }
}

static const char *table_title_acc(kb_model_kind k)
{
    switch (k) {
    case KB_MODEL_2PHASE: return "Table 3: The accuracy of the 2-phase model";
    case KB_MODEL_4PHASE: return "Table 4: The accuracy of the 4-phase model";
    default: return "The accuracy of the linear model";
    }
}

/* Thesis layout of dial settings: "F0E90". */
static void setting_label(char *buf, size_t len, int df, int de) { snprintf(buf, len, "F%dE%d", df, de); }

static const kb_ident_eval *find_eval(const kb_identify *id, const kb_ident_setting *st, const char *cad)
{
    for (size_t e = 0; e < st->neval; e++)
        if (!strcmp(kb_identify_run(id, st->eval[e].run)->info.cadence, cad))
            return &st->eval[e];
    return NULL;
}

/* Thesis Tables 1-2: per model, dial setting and phase the coefficients with their
 * standard errors (under each, with compare, the thesis's). */
static void print_coef_tables(const kb_identify *id, int compare)
{
    size_t ns = kb_identify_nsettings(id);
    static const char *const rowname[3] = {"f (N)", "k (N/m)", "c (N*s/m)"};
    static const int roworder[3] = {KB_COEF_F, KB_COEF_K, KB_COEF_C};
    char b1[32], b2[32], lab[32];

    for (int k = 0; k < kb_identify_nmodels(id); k++) {
        kb_model_kind kind = kb_identify_model(id, k);
        int np = kb_model_nphases(kind);
        printf("\n%s (coefficient +- standard error%s)\n\n", table_title_coef(kind),
               compare && kind != KB_MODEL_LINEAR ? "; under each: the thesis" : "");
        printf("%-16s %-11s", "Damping setting", "Coefficient");
        for (int p = 0; p < np; p++)
            printf(" %26s", kb_model_phase_name(kind, p));
        printf("\n");
        for (size_t s = 0; s < ns; s++) {
            const kb_ident_setting *st = kb_identify_setting(id, s);
            const kb_fit *fit = &st->fit[k];
            setting_label(lab, sizeof lab, st->dial_flexion, st->dial_extension);
            for (int r = 0; r < 3; r++) {
                printf("%-16s %-11s", r == 0 ? lab : "", rowname[r]);
                for (int p = 0; p < np; p++) {
                    int j = 3 * p + roworder[r];
                    fmt_num(b1, sizeof b1, fit->coef[j], 2);
                    fmt_num(b2, sizeof b2, fit->se[j], 2);
                    char cell[80];
                    snprintf(cell, sizeof cell, "%s +- %s", b1, b2);
                    printf(" %26s", cell);
                }
                printf("\n");
                double th[KB_IDENT_MAX_COEF];
                if (compare && kind != KB_MODEL_LINEAR &&
                    kb_thesis_coef(kind, st->dial_flexion, st->dial_extension, th) == KB_OK) {
                    printf("%-16s %-11s", "", "  thesis");
                    for (int p = 0; p < np; p++)
                        printf(" %26.2f", th[3 * p + roworder[r]]);
                    printf("\n");
                }
            }
            printf("%-16s %-11s rank %d of %d, condition %.3g, residual SD %.1f N, %zu samples\n", "", "",
                   fit->info.rank, fit->ncoef, fit->info.cond, fit->info.sigma, fit->info.n);
            if (fit->rank_deficient)
                printf("%-16s %-11s RANK DEFICIENT: %s\n", "", "", fit->note);
        }
    }
}

/* Thesis Tables 3-4: per model and dial setting the accuracy on each cadence (under
 * each, with compare, the thesis's). */
static void print_accuracy_tables(const kb_identify *id, int compare)
{
    size_t ns = kb_identify_nsettings(id), nc = kb_identify_ncadences(id);
    char lab[32];

    for (int k = 0; k < kb_identify_nmodels(id); k++) {
        kb_model_kind kind = kb_identify_model(id, k);
        int thesis = compare && kind != KB_MODEL_LINEAR;
        printf("\n%s%s\n\n", table_title_acc(kind), thesis ? " (second line per setting: the thesis)" : "");
        printf("%-16s", "");
        for (size_t c = 0; c < nc; c++) {
            char h[48];
            const char *cn = kb_identify_cadence(id, c);
            int gait = !strcmp(cn, "slow") || !strcmp(cn, "normal") || !strcmp(cn, "fast");
            snprintf(h, sizeof h, "%s%s", cn, gait ? " gait" : "");
            if (gait)
                h[0] = (char)(h[0] - 32);
            printf(" | %-22s", h);
        }
        printf("\n%-16s", "Damping setting");
        for (size_t c = 0; c < nc; c++)
            printf(" | %7s %7s %6s", "ME", "RMSE", "R^2");
        printf("\n");
        for (size_t s = 0; s < ns; s++) {
            const kb_ident_setting *st = kb_identify_setting(id, s);
            setting_label(lab, sizeof lab, st->dial_flexion, st->dial_extension);
            printf("%-16s", lab);
            for (size_t c = 0; c < nc; c++) {
                const kb_ident_eval *ev = find_eval(id, st, kb_identify_cadence(id, c));
                if (!ev) {
                    printf(" | %7s %7s %6s", "-", "-", "-");
                    continue;
                }
                char me[32], rm[32], r2[32];
                fmt_num(me, sizeof me, ev->m[k].me, 1);
                fmt_num(rm, sizeof rm, ev->m[k].rmse, 1);
                fmt_num(r2, sizeof r2, ev->m[k].r2_pct, 1);
                printf(" | %7s %7s %6s", me, rm, r2);
            }
            printf("\n");
            if (thesis) {
                printf("%-16s", "  thesis");
                for (size_t c = 0; c < nc; c++) {
                    double me, rm, r2;
                    if (kb_thesis_accuracy(kind, st->dial_flexion, st->dial_extension, kb_identify_cadence(id, c), &me,
                                           &rm, &r2) == KB_OK)
                        printf(" | %7.1f %7.1f %6.1f", me, rm, r2);
                    else
                        printf(" | %7s %7s %6s", "-", "-", "-");
                }
                printf("\n");
            }
        }
    }
}

static void print_text(const kb_file *f, const kb_identify *id, int compare)
{
    const kb_identify_opts *o = kb_identify_options(id);

    int knee = 0;
    for (int k = 0; k < kb_identify_nmodels(id); k++)
        knee |= kb_identify_model(id, k) != KB_MODEL_LINEAR;
    printf("Fit: %s cadence, %s; velocity: Savitzky-Golay degree %d over %d samples.\n", o->fit_cadence,
           o->cycles_all ? "all gait cycles" : "one gait cycle", o->sg.order, 2 * o->sg.half_window + 1);
    if (knee)
        printf("Switch constants %s: v0 %g m/s, x0 %g m, x_hy %g m, k_set %g /s, k_reset %g /s.\n", o->sw_preset,
               o->sw.v0, o->sw.x0, o->sw.x_hy, o->sw.k_set, o->sw.k_reset);
    if (!o->cycles_all)
        printf("Gait cycle %d of each run (heel strike to heel strike); runs that are not gait cycles "
               "are used whole.\n",
               o->fit_cycle);

    print_coef_tables(id, compare);
    print_accuracy_tables(id, compare);
    for (size_t i = 0; i < kb_file_nnotes(f); i++)
        printf("\nNote: %s", kb_tty(kb_file_note(f, i)));
    for (size_t i = 0; i < kb_identify_nnotes(id); i++)
        printf("\nNote: %s", kb_tty(kb_identify_note(id, i)));
    printf("\nUnits of ME and RMSE are N, R^2 is in %%; metrics over the %s of each run. The %s column "
           "is the fit itself, the others are validation.\n",
           o->cycles_all ? "gait cycles" : "selected gait cycle", o->fit_cadence);
}

static void print_csv(const kb_identify *id)
{
    size_t ns = kb_identify_nsettings(id);
    printf("# coefficients (per phase; se_ = standard error, empty when outside the numerical rank)\n");
    printf("model,dial_flexion,dial_extension,phase,f_N,k_N_per_m,c_Ns_per_m,se_f_N,se_k_N_per_m,se_c_Ns_per_m,"
           "rank,n_coefficients,condition,n_samples\n");
    for (int k = 0; k < kb_identify_nmodels(id); k++) {
        kb_model_kind kind = kb_identify_model(id, k);
        for (size_t s = 0; s < ns; s++) {
            const kb_ident_setting *st = kb_identify_setting(id, s);
            const kb_fit *fit = &st->fit[k];
            for (int p = 0; p < kb_model_nphases(kind); p++) {
                printf("%s,%d,%d,%s,%.17g,%.17g,%.17g", kb_model_name(kind), st->dial_flexion, st->dial_extension,
                       kb_model_phase_name(kind, p), fit->coef[3 * p + KB_COEF_F], fit->coef[3 * p + KB_COEF_K],
                       fit->coef[3 * p + KB_COEF_C]);
                int js[3] = {3 * p + KB_COEF_F, 3 * p + KB_COEF_K, 3 * p + KB_COEF_C};
                for (int q = 0; q < 3; q++) {
                    if (isfinite(fit->se[js[q]]))
                        printf(",%.17g", fit->se[js[q]]);
                    else
                        printf(",");
                }
                printf(",%d,%d,%.6g,%zu\n", fit->info.rank, fit->ncoef, fit->info.cond, fit->info.n);
            }
        }
    }
    printf("\n# accuracy (ME, RMSE in N; R2 in %%; fitted_on = 1 for the fit set)\n");
    printf("model,dial_flexion,dial_extension,cadence,ME_N,RMSE_N,R2_pct,run,fitted_on,n\n");
    for (int k = 0; k < kb_identify_nmodels(id); k++)
        for (size_t s = 0; s < ns; s++) {
            const kb_ident_setting *st = kb_identify_setting(id, s);
            for (size_t e = 0; e < st->neval; e++) {
                const kb_prep_run *p = kb_identify_run(id, st->eval[e].run);
                const kb_metrics *m = &st->eval[e].m[k];
                char cad[4 * sizeof p->info.cadence], run[4 * KB_RUN_ID_MAX]; /* text cells (kb_esc_csv) */
                kb_esc_csv(cad, sizeof cad, p->info.cadence);
                kb_esc_csv(run, sizeof run, p->info.id);
                printf("%s,%d,%d,%s,%.17g,%.17g,%.17g,%s,%d,%zu\n", kb_model_name(kb_identify_model(id, k)),
                       st->dial_flexion, st->dial_extension, cad, m->me, m->rmse, m->r2_pct, run, st->eval[e].fitted_on,
                       m->n);
            }
        }
}

/* JSON has no NaN: non-finite numbers become null. */
static json_t *jnum(double v) { return isfinite(v) ? json_real(v) : json_null(); }

static int print_json(const kb_file *f, const kb_identify *id, const char *path)
{
    const kb_identify_opts *o = kb_identify_options(id);
    json_t *root = json_object(), *models = json_array();
    if (!root || !models)
        return KB_ENOMEM;
    json_object_set_new(root, "file", json_string(path));
    json_object_set_new(root, "software", json_string("kneebench " PACKAGE_VERSION));
    json_object_set_new(
        root, "options",
        json_pack("{s:s, s:s, s:i, s:{s:s, s:f, s:f, s:f, s:f, s:f}, s:{s:s, s:i, s:i}}", "fit_cadence", o->fit_cadence,
                  "cycles", o->cycles_all ? "all" : "one", "fit_cycle", o->fit_cycle, "switch", "preset", o->sw_preset,
                  "v0_m_per_s", o->sw.v0, "x0_m", o->sw.x0, "x_hy_m", o->sw.x_hy, "k_set_per_s", o->sw.k_set,
                  "k_reset_per_s", o->sw.k_reset, "velocity", "method", "savitzky-golay", "order", o->sg.order,
                  "half_window", o->sg.half_window));
    for (int k = 0; k < kb_identify_nmodels(id); k++) {
        kb_model_kind kind = kb_identify_model(id, k);
        json_t *jm = json_object(), *phases = json_array(), *settings = json_array();
        for (int p = 0; p < kb_model_nphases(kind); p++)
            json_array_append_new(phases, json_string(kb_model_phase_name(kind, p)));
        json_object_set_new(jm, "model", json_string(kb_model_name(kind)));
        json_object_set_new(jm, "phases", phases);
        for (size_t s = 0; s < kb_identify_nsettings(id); s++) {
            const kb_ident_setting *st = kb_identify_setting(id, s);
            const kb_fit *fit = &st->fit[k];
            json_t *js = json_object(), *coef = json_object(), *acc = json_array();
            json_object_set_new(js, "setting", json_string(st->name));
            json_object_set_new(js, "dial_flexion", json_integer(st->dial_flexion));
            json_object_set_new(js, "dial_extension", json_integer(st->dial_extension));
            json_object_set_new(js, "rank", json_integer(fit->info.rank));
            json_object_set_new(js, "n_coefficients", json_integer(fit->ncoef));
            json_object_set_new(js, "condition", jnum(fit->info.cond));
            json_object_set_new(js, "sigma_N", jnum(fit->info.sigma));
            json_object_set_new(js, "n_samples", json_integer((json_int_t)fit->info.n));
            json_object_set_new(js, "rank_deficient", json_boolean(fit->rank_deficient));
            json_object_set_new(js, "note", json_string(fit->note));
            for (int p = 0; p < kb_model_nphases(kind); p++) {
                const double *c = fit->coef + 3 * p, *e = fit->se + 3 * p;
                json_object_set_new(coef, kb_model_phase_name(kind, p),
                                    json_pack("{s:o, s:o, s:o, s:o, s:o, s:o}", "c_Ns_per_m", jnum(c[KB_COEF_C]),
                                              "k_N_per_m", jnum(c[KB_COEF_K]), "f_N", jnum(c[KB_COEF_F]),
                                              "se_c_Ns_per_m", jnum(e[KB_COEF_C]), "se_k_N_per_m",
                                              jnum(e[KB_COEF_K]), "se_f_N", jnum(e[KB_COEF_F])));
            }
            json_object_set_new(js, "coefficients", coef);
            for (size_t e = 0; e < st->neval; e++) {
                const kb_prep_run *p = kb_identify_run(id, st->eval[e].run);
                const kb_metrics *m = &st->eval[e].m[k];
                json_array_append_new(acc, json_pack("{s:s, s:s, s:b, s:I, s:o, s:o, s:o}", "run", p->info.id,
                                                     "cadence", p->info.cadence, "fitted_on", st->eval[e].fitted_on,
                                                     "n", (json_int_t)m->n, "ME_N", jnum(m->me), "RMSE_N",
                                                     jnum(m->rmse), "R2_pct", jnum(m->r2_pct)));
            }
            json_object_set_new(js, "accuracy", acc);
            json_array_append_new(settings, js);
        }
        json_object_set_new(jm, "settings", settings);
        json_array_append_new(models, jm);
    }
    json_object_set_new(root, "models", models);
    json_t *notes = json_array();
    for (size_t i = 0; i < kb_file_nnotes(f); i++)
        json_array_append_new(notes, json_string(kb_file_note(f, i)));
    for (size_t i = 0; i < kb_identify_nnotes(id); i++)
        json_array_append_new(notes, json_string(kb_identify_note(id, i)));
    json_object_set_new(root, "left_out", notes);
    /* 17 significant digits: the numbers round-trip exactly. */
    int rc = json_dumpf(root, stdout, JSON_INDENT(2) | JSON_REAL_PRECISION(17) | JSON_PRESERVE_ORDER);
    printf("\n");
    json_decref(root);
    return rc ? KB_EIO : KB_OK;
}

/* Figure 11 / appendix A of the thesis: per dial setting, one panel per cadence with
 * the measured force (solid) and each model's prediction over the selected samples. */
static int plot_settings(const kb_identify *id, const char *dir)
{
    const kb_identify_opts *o = kb_identify_options(id);
    if (mkdir(dir, 0777) != 0 && errno != EEXIST)
        return kb_error(KB_EIO, "%s: cannot create the plot directory: %s", dir, strerror(errno));
    for (size_t s = 0; s < kb_identify_nsettings(id); s++) {
        const kb_ident_setting *st = kb_identify_setting(id, s);
        kb_plot *pl = NULL;
        char path[1024], title[128], lab[32];
        int rc, npanel = (int)st->neval;
        if (npanel < 1)
            continue;
        rc = kb_plot_new(npanel, 1, 1200, 330 * npanel + 60, &pl);
        if (rc)
            return rc;
        setting_label(lab, sizeof lab, st->dial_flexion, st->dial_extension);
        snprintf(title, sizeof title, "Measured and predicted cylinder force, damping setting %s", lab);
        kb_plot_title(pl, title);
        /* Panels in the cadence order of the tables (fast, normal, slow). */
        int panel = 0;
        for (size_t c = 0; c < kb_identify_ncadences(id); c++)
            for (size_t e = 0; e < st->neval; e++) {
                const kb_prep_run *p = kb_identify_run(id, st->eval[e].run);
                if (strcmp(p->info.cadence, kb_identify_cadence(id, c)))
                    continue;
                double *tt = malloc(sizeof(double) * p->nsel), *fm = malloc(sizeof(double) * p->nsel),
                       *pred = malloc(sizeof(double) * p->n), *fp = malloc(sizeof(double) * p->nsel);
                if (!tt || !fm || !pred || !fp) {
                    free(tt), free(fm), free(pred), free(fp);
                    kb_plot_free(pl);
                    return kb_error(KB_ENOMEM, "out of memory");
                }
                size_t m = 0;
                double t0 = NAN;
                for (size_t i = 0; i < p->n; i++)
                    if (p->sel[i]) {
                        if (!isfinite(t0))
                            t0 = p->t[i];
                        tt[m] = p->t[i] - t0;
                        fm[m++] = p->F[i];
                    }
                char ptitle[160];
                snprintf(ptitle, sizeof ptitle, "%s walking (%s%s)", p->info.cadence, p->info.id,
                         st->eval[e].fitted_on ? ", fit" : ", validation");
                kb_plot_panel(pl, panel, ptitle,
                              o->cycles_all || p->info.cycles <= 1 ? "time from first selected sample [s]"
                                                                   : "time from heel strike [s]",
                              "cylinder force [N]");
                kb_plot_series(pl, panel, "measured", m, tt, fm,
                               &(kb_plot_style){.color = 0, .line = KB_LINE_SOLID, .width = 2.0});
                for (int k = 0; k < kb_identify_nmodels(id); k++) {
                    kb_model_kind kind = kb_identify_model(id, k);
                    if (kb_fit_predict(&st->fit[k], &o->sw, p, pred) != KB_OK)
                        continue;
                    size_t q = 0;
                    for (size_t i = 0; i < p->n; i++)
                        if (p->sel[i])
                            fp[q++] = pred[i];
                    char label[64];
                    snprintf(label, sizeof label, "%s model (R2 %.1f %%)",
                             kind == KB_MODEL_4PHASE ? "4-phase" : kind == KB_MODEL_2PHASE ? "2-phase" : "linear",
                             st->eval[e].m[k].r2_pct);
                    kb_plot_series(pl, panel, label, q, tt, fp,
                                   &(kb_plot_style){.color = kind == KB_MODEL_4PHASE ? 2 : kind == KB_MODEL_2PHASE ? 1 : 3,
                                                    .line = kind == KB_MODEL_4PHASE ? KB_LINE_DOTTED : KB_LINE_DASHED,
                                                    .width = 1.6});
                }
                free(tt), free(fm), free(pred), free(fp);
                panel++;
            }
        snprintf(path, sizeof path, "%s/%s.png", dir, st->name);
        rc = kb_plot_write(pl, path);
        kb_plot_free(pl);
        if (rc)
            return rc;
    }
    return KB_OK;
}

/* Every run left out by the reader rules (kb_file.h) is not "no runs": say why. */
static int runs_left(const kb_file *f)
{
    if (kb_file_nruns(f) == 0 && kb_file_nnotes(f) > 0)
        return kb_error(KB_ENOENT, "no run of the campaign has samples to fit (%zu left out; %s)",
                        kb_file_nnotes(f), kb_file_note(f, 0));
    return KB_OK;
}

/* Provenance of each saved model (kb_prov.h): the runs identify read, their hash, this
 * build and command line, the switch constants and the velocity estimate. */
static int save_provenance(kb_file *f, const kb_identify *id, const char *prefix, int argc, char **argv)
{
    size_t n = kb_identify_nruns(id);
    const char **runs = malloc((n ? n : 1) * sizeof *runs);
    const kb_identify_opts *o = kb_identify_options(id);
    char vel[128], path[160];
    kb_prov p;
    int rc;
    if (!runs)
        return kb_error(KB_ENOMEM, "out of memory");
    for (size_t i = 0; i < n; i++)
        runs[i] = kb_identify_run(id, i)->info.id;
    rc = kb_prov_init(&p, f, runs, n, argc, argv);
    free(runs);
    snprintf(vel, sizeof vel, "savitzky-golay order %d half-window %d", o->sg.order, o->sg.half_window);
    kb_prov_set_method(&p, &o->sw, o->sw_preset, vel);
    for (int k = 0; rc == KB_OK && k < kb_identify_nmodels(id); k++) {
        snprintf(path, sizeof path, "/models/%s%s", prefix ? prefix : "", kb_model_name(kb_identify_model(id, k)));
        rc = kb_prov_write(f, path, &p);
    }
    return rc;
}

static const struct option lo[] = {{"model", required_argument, 0, 'm'},
                                   {"fit-cadence", required_argument, 0, 'C'},
                                   {"cycles", required_argument, 0, 'c'},
                                   {"fit-cycle", required_argument, 0, 'n'},
                                   {"switch", required_argument, 0, 's'},
                                   {"v0", required_argument, 0, 1},
                                   {"x0", required_argument, 0, 2},
                                   {"x-hy", required_argument, 0, 3},
                                   {"k-set", required_argument, 0, 4},
                                   {"k-reset", required_argument, 0, 5},
                                   {"sg-order", required_argument, 0, 6},
                                   {"sg-half-window", required_argument, 0, 7},
                                   {"format", required_argument, 0, 'f'},
                                   {"compare-thesis", no_argument, 0, 8},
                                   {"save", no_argument, 0, 9},
                                   {"save-prefix", required_argument, 0, 10},
                                   {"plot", required_argument, 0, 'p'},
                                   {"quiet", no_argument, 0, 'q'},
                                   {"help", no_argument, 0, 'h'},
                                   {"version", no_argument, 0, 'V'},
                                   {0, 0, 0, 0}};

/* What the command line asks for. */
typedef struct ident_args {
    kb_identify_opts o;
    kb_model_kind models[KB_IDENT_MAX_MODELS];
    int nmodels, fmt, compare, save, custom;
    const char *prefix, *plotdir, *path;
} ident_args;

/* One option of the identification into *a: -1 when taken, else the exit code. */
static int parse_option(int opt, ident_args *a)
{
    double d;
    int rc;
    switch (opt) {
    case 'm':
        if (!strcmp(optarg, "both")) {
            a->models[0] = KB_MODEL_2PHASE, a->models[1] = KB_MODEL_4PHASE, a->nmodels = 2;
        } else if (kb_model_parse(optarg, &a->models[0]) == KB_OK) {
            a->nmodels = 1;
        } else {
            kb_err("--model: '%s' is not both, 2phase, 4phase or linear", optarg);
            return KB_EXIT_USAGE;
        }
        break;
    case 'C': /* saved with the models and matched against the runs' cadences */
        if ((rc = kb_name_check(KB_NAME_CADENCE, optarg))) {
            kb_err("--fit-cadence: %s", kb_strerror(rc));
            return KB_EXIT_DATA;
        }
        snprintf(a->o.fit_cadence, sizeof a->o.fit_cadence, "%s", optarg);
        break;
    case 'c':
        if (!strcmp(optarg, "one"))
            a->o.cycles_all = 0;
        else if (!strcmp(optarg, "all"))
            a->o.cycles_all = 1;
        else {
            kb_err("--cycles: '%s' is not one or all", optarg);
            return KB_EXIT_USAGE;
        }
        break;
    case 'n':
        if (parse_int(optarg, &a->o.fit_cycle) || a->o.fit_cycle < 0) {
            kb_err("--fit-cycle: '%s' is not a cycle index (0, 1, ...)", optarg);
            return KB_EXIT_USAGE;
        }
        break;
    case 's':
        if (kb_switch_preset(optarg, &a->o.sw) != KB_OK) {
            kb_err("--switch: %s", kb_strerror(KB_EINVAL));
            return KB_EXIT_USAGE;
        }
        snprintf(a->o.sw_preset, sizeof a->o.sw_preset, "%s", optarg);
        break;
    case 1:
    case 2:
    case 3:
    case 4:
    case 5:
        if (parse_double(optarg, &d) || !(d > 0)) {
            kb_err("--%s: '%s' is not a positive number", lo[opt + 4].name, optarg);
            return KB_EXIT_USAGE;
        }
        if (opt == 1)
            a->o.sw.v0 = d;
        if (opt == 2)
            a->o.sw.x0 = d;
        if (opt == 3)
            a->o.sw.x_hy = d;
        if (opt == 4)
            a->o.sw.k_set = d;
        if (opt == 5)
            a->o.sw.k_reset = d;
        a->custom = 1;
        break;
    case 6:
        if (parse_int(optarg, &a->o.sg.order)) {
            kb_err("--sg-order: '%s' is not an integer", optarg);
            return KB_EXIT_USAGE;
        }
        break;
    case 7:
        if (parse_int(optarg, &a->o.sg.half_window)) {
            kb_err("--sg-half-window: '%s' is not an integer", optarg);
            return KB_EXIT_USAGE;
        }
        break;
    case 8: a->compare = 1; break;
    case 9: a->save = 1; break;
    case 10: { /* /models/<P><model> must be a name: P4phase is checked */
        char g[128];
        snprintf(g, sizeof g, "%s4phase", optarg);
        if ((rc = kb_name_check(KB_NAME_GROUP, g))) {
            kb_err("--save-prefix: %s", kb_strerror(rc));
            return KB_EXIT_DATA;
        }
        a->save = 1;
        a->prefix = optarg;
        break;
    }
    }
    return -1;
}

/* Options into *a, the switch constants and the velocity estimate checked: -1 to go
 * on, else the exit code (help, version, usage error). */
static int parse_args(int argc, char **argv, ident_args *a)
{
    int opt, rc;
    *a = (ident_args){
        .o = kb_identify_default(), .models = {KB_MODEL_2PHASE, KB_MODEL_4PHASE}, .nmodels = 2, .fmt = FMT_TEXT};
    while ((opt = getopt_long(argc, argv, "m:f:p:qh", lo, NULL)) != -1) {
        switch (opt) {
        case 'f':
            if (!strcmp(optarg, "text"))
                a->fmt = FMT_TEXT;
            else if (!strcmp(optarg, "csv"))
                a->fmt = FMT_CSV;
            else if (!strcmp(optarg, "json"))
                a->fmt = FMT_JSON;
            else {
                kb_err("--format: '%s' is not text, csv or json", optarg);
                return KB_EXIT_USAGE;
            }
            break;
        case 'p': a->plotdir = optarg; break;
        case 'q': kb_log_set_level(KB_LOG_ERROR); break;
        case 'h': usage(stdout); return KB_EXIT_OK;
        case 'V': kb_cli_version(argv[0]); return KB_EXIT_OK;
        case '?': usage(stderr); return KB_EXIT_USAGE;
        default:
            if ((rc = parse_option(opt, a)) >= 0)
                return rc;
        }
    }
    if (optind != argc - 1) {
        kb_err("expected one campaign file (got %d arguments)", argc - optind);
        usage(stderr);
        return KB_EXIT_USAGE;
    }
    a->path = argv[optind];
    if (a->custom) {
        strncat(a->o.sw_preset, "+custom", sizeof a->o.sw_preset - strlen(a->o.sw_preset) - 1);
    }
    if ((rc = kb_switch_check(&a->o.sw)) || (rc = kb_sg_check(&a->o.sg))) {
        kb_err("%s", kb_strerror(rc));
        return KB_EXIT_USAGE;
    }
    return -1;
}

/* The campaign file, open (for writing with --save) and checked: runs long enough for
 * the velocity estimate, and some left. -1 when open, else the exit code. */
static int open_campaign(const ident_args *a, kb_file **f)
{
    char need[96];
    int rc;
    snprintf(need, sizeof need, "the velocity estimate (a degree-%d polynomial)", a->o.sg.order);
    rc = kb_file_open(a->path, a->save, f);
    if (rc) {
        kb_err("%s", kb_strerror(rc));
        return kb_exit_code(rc);
    }
    if ((rc = kb_file_require_samples(*f, (size_t)a->o.sg.order + 1, need)) || (rc = runs_left(*f))) {
        kb_err("%s: %s", a->path, kb_strerror(rc));
        kb_file_close(*f);
        return kb_exit_code(rc);
    }
    if (kb_file_live(*f))
        kb_warn("%s", kb_file_live(*f));
    for (size_t i = 0; i < kb_file_nnotes(*f); i++)
        kb_warn("%s", kb_file_note(*f, i));
    return -1;
}

/* What the identification noted, and every rank-deficient fit, as warnings. */
static void warn_notes(const ident_args *a, const kb_identify *id)
{
    for (size_t i = 0; i < kb_identify_nnotes(id); i++)
        kb_warn("%s", kb_identify_note(id, i));
    for (size_t s = 0; s < kb_identify_nsettings(id); s++)
        for (int k = 0; k < a->nmodels; k++) {
            const kb_fit *fit = &kb_identify_setting(id, s)->fit[k];
            if (fit->rank_deficient)
                kb_warn("%s, %s model: %s", kb_identify_setting(id, s)->name, kb_model_name(fit->kind), fit->note);
        }
}

/* The tables in the format asked for, then --save and --plot: KB_OK or the first
 * error, logged. */
static int report(const ident_args *a, kb_file *f, const kb_identify *id, int argc, char **argv)
{
    int rc = KB_OK;
    if (a->fmt == FMT_TEXT)
        print_text(f, id, a->compare);
    else if (a->fmt == FMT_CSV)
        print_csv(id);
    else if ((rc = print_json(f, id, a->path)) != KB_OK)
        kb_err("cannot write JSON: %s", kb_strerror(rc));
    if (rc == KB_OK && a->save) {
        rc = kb_identify_save(f, id, a->prefix);
        if (rc == KB_OK)
            rc = save_provenance(f, id, a->prefix, argc, argv);
        if (rc)
            kb_err("%s: %s", a->path, kb_strerror(rc));
        else
            kb_info("saved %d model(s) under /models in %s", a->nmodels, a->path);
    }
    if (rc == KB_OK && a->plotdir) {
        rc = plot_settings(id, a->plotdir);
        if (rc)
            kb_err("--plot: %s", kb_strerror(rc));
        else
            kb_info("wrote %zu plot(s) to %s", kb_identify_nsettings(id), a->plotdir);
    }
    return rc;
}

int main(int argc, char **argv)
{
    ident_args a;
    kb_file *f = NULL;
    kb_identify *id = NULL;
    int rc;

    kb_log_init(argv[0], KB_LOG_INFO);
    if ((rc = parse_args(argc, argv, &a)) >= 0 || (rc = open_campaign(&a, &f)) >= 0)
        return rc;
    rc = kb_identify_campaign(f, &a.o, a.models, a.nmodels, &id);
    if (rc) {
        kb_err("%s: %s", a.path, kb_strerror(rc));
        kb_file_close(f);
        return kb_exit_code(rc);
    }
    warn_notes(&a, id);
    rc = report(&a, f, id, argc, argv);
    kb_identify_free(id);
    kb_file_close(f);
    return kb_exit_code(rc);
}
