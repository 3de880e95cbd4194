/* dump_design.c — the least-squares problems kneebench-identify solves, written out so
 * a reference implementation (bench/numpy_ref.py, numpy.linalg.lstsq) can solve the
 * very same design matrices, and timed here with our solver (kb_lsq_solve, LAPACK SVD).
 *
 * Usage: dump_design CAMPAIGN.h5 OUT.h5
 * For every dial setting and both models (2-phase, 4-phase) it builds A and y exactly
 * as kb_fit_runs does (kb_model_weights over each fit-set run, kb_model_design, the
 * selected samples), stores /fits/<setting>_<model>/{A,y,coef} (coef: our solution)
 * and prints the time of the solves alone. Design construction is not timed: numpy's
 * side is given it ready-made. */
#include "kb_error.h"
#include "kb_file.h"
#include "kb_identify.h"
#include "kb_model.h"
#include "kb_regress.h"

#include <hdf5.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static void put(hid_t g, const char *name, int rank, const hsize_t *dims, const double *v)
{
    hid_t sp = H5Screate_simple(rank, dims, NULL);
    hid_t d = H5Dcreate2(g, name, H5T_IEEE_F64LE, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    H5Dwrite(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v);
    H5Dclose(d);
    H5Sclose(sp);
}

/* The fit set of setting st into runs (room for 32): its runs recorded at the fit
 * cadence. Returns how many. */
static size_t fit_set(const kb_identify *id, const kb_ident_setting *st, kb_prep_run **runs)
{
    size_t nr = 0;
    for (size_t e = 0; e < st->neval && nr < 32; e++)
        if (st->eval[e].fitted_on)
            runs[nr++] = (kb_prep_run *)kb_identify_run(id, st->eval[e].run);
    return nr;
}

/* One problem: A and y built as kb_fit_runs builds them for model KIND over the nr
 * runs, solved (the solve alone timed into *solve_s) and stored with our solution under
 * fits/<setting>_<model>; *total_rows grows by A's rows. -1 to go on, else the exit
 * code (a message said why). */
static int dump_problem(hid_t fits, const kb_ident_setting *st, kb_model_kind kind, const kb_identify_opts *o,
                        kb_prep_run *const *runs, size_t nr, double *solve_s, size_t *total_rows)
{
    int np = kb_model_nphases(kind), nc = kb_model_ncoef(kind), rc;
    size_t rows = 0, maxn = 0, r = 0;
    for (size_t k = 0; k < nr; k++) {
        rows += runs[k]->nsel;
        if (runs[k]->n > maxn)
            maxn = runs[k]->n;
    }
    double *A = malloc(sizeof(double) * rows * nc), *y = malloc(sizeof(double) * rows);
    double *W = malloc(sizeof(double) * maxn * np), *Ar = malloc(sizeof(double) * maxn * nc);
    double coef[KB_IDENT_MAX_COEF], se[KB_IDENT_MAX_COEF];
    kb_lsq_info info;
    kb_lsq *w = kb_lsq_new(rows, nc);
    if (!A || !y || !W || !Ar || !w) {
        fprintf(stderr, "dump_design: out of memory\n");
        return 1;
    }
    for (size_t k = 0; k < nr; k++) {
        const kb_prep_run *p = runs[k];
        if ((rc = kb_model_weights(kind, &o->sw, p->n, p->t, p->x, p->v, W, NULL))) {
            fprintf(stderr, "dump_design: %s\n", kb_strerror(rc));
            return 1;
        }
        kb_model_design(kind, p->n, W, p->x, p->v, Ar);
        for (size_t i = 0; i < p->n; i++)
            if (p->sel[i]) {
                memcpy(A + r * nc, Ar + i * nc, sizeof(double) * nc);
                y[r++] = p->F[i];
            }
    }
    double t0 = now();
    rc = kb_lsq_solve(w, rows, nc, A, y, o->rcond, coef, se, &info);
    *solve_s += now() - t0;
    if (rc && rc != KB_ERANK) {
        fprintf(stderr, "dump_design: %s\n", kb_strerror(rc));
        return 1;
    }
    char name[64];
    snprintf(name, sizeof name, "%s_%s", st->name, kb_model_name(kind));
    hid_t g = H5Gcreate2(fits, name, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    hsize_t dA[2] = {rows, (hsize_t)nc}, dy[1] = {rows}, dc[1] = {(hsize_t)nc};
    put(g, "A", 2, dA, A);
    put(g, "y", 1, dy, y);
    put(g, "coef", 1, dc, coef);
    H5Gclose(g);
    *total_rows += rows;
    kb_lsq_free(w);
    free(A), free(y), free(W), free(Ar);
    return -1;
}

int main(int argc, char **argv)
{
    if (argc != 3) {
        fprintf(stderr, "usage: dump_design CAMPAIGN.h5 OUT.h5\n");
        return 2;
    }
    kb_file *f;
    kb_identify *id;
    kb_identify_opts o = kb_identify_default();
    kb_model_kind models[2] = {KB_MODEL_2PHASE, KB_MODEL_4PHASE};
    int rc = kb_file_open(argv[1], 0, &f);
    if (!rc)
        rc = kb_identify_campaign(f, &o, models, 2, &id);
    if (rc) {
        fprintf(stderr, "dump_design: %s\n", kb_strerror(rc));
        return 1;
    }
    hid_t out = H5Fcreate(argv[2], H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    hid_t fits = H5Gcreate2(out, "fits", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    double solve_s = 0;
    size_t nproblems = 0, total_rows = 0;
    for (size_t si = 0; si < kb_identify_nsettings(id); si++) {
        const kb_ident_setting *st = kb_identify_setting(id, si);
        kb_prep_run *runs[32];
        size_t nr = fit_set(id, st, runs);
        for (int m = 0; m < 2; m++) {
            if ((rc = dump_problem(fits, st, models[m], &o, runs, nr, &solve_s, &total_rows)) >= 0)
                return rc;
            nproblems++;
        }
    }
    H5Gclose(fits);
    H5Fclose(out);
    kb_identify_free(id);
    kb_file_close(f);
    printf("C solve (kb_lsq_solve, LAPACK SVD): %zu problems, %zu rows in all: %.6f s\n", nproblems, total_rows,
           solve_s);
    return 0;
}
