/* The thesis's tables (kb_thesis.h). Tables 1, 3 and 4 are read from their CSVs ("#"
 * comment lines, one header row, comma-separated values, columns found by name);
 * Table 2 comes from the library, which compiles it in (src/data). */
#include "kb_thesis.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "kb_cli.h"
#include "kb_error.h"
#include "kb_world.h"

/* Splits line into at most max fields in place; returns the count. */
static int kb_split(char *line, char **f, int max)
{
    int n = 0;
    char *s = line;
    line[strcspn(line, "\r\n")] = '\0';
    while (n < max) {
        f[n++] = s;
        s = strchr(s, ',');
        if (!s)
            break;
        *s++ = '\0';
    }
    return n;
}

static int kb_col(char **hdr, int nh, const char *name)
{
    for (int i = 0; i < nh; i++)
        if (!strcmp(hdr[i], name))
            return i;
    return -1;
}

/* Calls row(fields, ctx) for each data row whose columns satisfy match; the header's
 * fields are passed once as hdr. */
typedef int (*kb_row_fn)(char **hdr, int nh, char **f, int nf, void *ctx);

static int kb_thesis_scan(const char *file, kb_row_fn fn, void *ctx)
{
    char path[1024], line[1024], hline[1024];
    char *hdr[32], *f[32];
    int nh = 0, rc = KB_ENOENT;
    FILE *fp;
    if (kb_cli_datafile(file, "identify/data", path, sizeof path) != 0)
        return kb_error(KB_ENOENT, "%s: thesis table not found (looked in %s)", file, path);
    fp = fopen(path, "r");
    if (!fp)
        return kb_error(KB_EIO, "%s: cannot open the thesis table", path);
    while (fgets(line, sizeof line, fp)) {
        if (line[0] == '#' || line[0] == '\n')
            continue;
        if (!nh) {
            memcpy(hline, line, sizeof line);
            nh = kb_split(hline, hdr, 32);
            continue;
        }
        int nf = kb_split(line, f, 32);
        if (fn(hdr, nh, f, nf, ctx)) {
            rc = KB_OK;
            break;
        }
    }
    fclose(fp);
    return rc;
}

struct kb_coef_ctx {
    kb_model_kind kind;
    int df, de, found;
    double *coef;
};

static int kb_coef_row(char **hdr, int nh, char **f, int nf, void *vctx)
{
    struct kb_coef_ctx *c = vctx;
    int idf = kb_col(hdr, nh, "dial_flexion"), ide = kb_col(hdr, nh, "dial_extension"),
        iph = kb_col(hdr, nh, "phase"), ic = kb_col(hdr, nh, "c_Ns_per_m"), ik = kb_col(hdr, nh, "k_N_per_m"),
        iff = kb_col(hdr, nh, "f_N");
    if (idf < 0 || ide < 0 || iph < 0 || ic < 0 || ik < 0 || iff < 0 || nf < nh)
        return 0;
    if (atoi(f[idf]) != c->df || atoi(f[ide]) != c->de)
        return 0;
    for (int p = 0; p < kb_model_nphases(c->kind); p++)
        if (!strcmp(f[iph], kb_model_phase_name(c->kind, p))) {
            c->coef[3 * p + KB_COEF_C] = atof(f[ic]);
            c->coef[3 * p + KB_COEF_K] = atof(f[ik]);
            c->coef[3 * p + KB_COEF_F] = atof(f[iff]);
            c->found |= 1 << p;
        }
    return c->found == (1 << kb_model_nphases(c->kind)) - 1;
}

int kb_thesis_coef(kb_model_kind kind, int dial_flexion, int dial_extension, double *coef)
{
    /* Table 2 is compiled into the library (the emulator's truth): one copy in the tree. */
    if (kind == KB_MODEL_4PHASE) {
        int rc = kb_world_table2(dial_flexion, dial_extension, coef);
        return rc == KB_EINVAL ? kb_error(KB_ENOENT, "thesis Table 2 has no entry for F%03dE%03d", dial_flexion,
                                          dial_extension)
                               : rc;
    }
    if (kind != KB_MODEL_2PHASE)
        return kb_error(KB_ENOENT, "the thesis has no %s model", kb_model_name(kind));
    struct kb_coef_ctx c = {kind, dial_flexion, dial_extension, 0, coef};
    const char *file = "thesis-table1-2phase.csv";
    int rc = kb_thesis_scan(file, kb_coef_row, &c);
    if (rc == KB_ENOENT && c.found != (1 << kb_model_nphases(kind)) - 1)
        return kb_error(KB_ENOENT, "%s has no complete entry for F%03dE%03d", file, dial_flexion, dial_extension);
    return rc;
}

struct kb_acc_ctx {
    const char *model, *cadence;
    int df, de;
    double *me, *rmse, *r2;
};

static int kb_acc_row(char **hdr, int nh, char **f, int nf, void *vctx)
{
    struct kb_acc_ctx *c = vctx;
    int im = kb_col(hdr, nh, "model"), idf = kb_col(hdr, nh, "dial_flexion"), ide = kb_col(hdr, nh, "dial_extension"),
        ica = kb_col(hdr, nh, "cadence"), ime = kb_col(hdr, nh, "ME_N"), irm = kb_col(hdr, nh, "RMSE_N"),
        ir2 = kb_col(hdr, nh, "R2_pct");
    if (im < 0 || idf < 0 || ide < 0 || ica < 0 || ime < 0 || irm < 0 || ir2 < 0 || nf < nh)
        return 0;
    if (strcmp(f[im], c->model) || atoi(f[idf]) != c->df || atoi(f[ide]) != c->de || strcmp(f[ica], c->cadence))
        return 0;
    *c->me = atof(f[ime]);
    *c->rmse = atof(f[irm]);
    *c->r2 = atof(f[ir2]);
    return 1;
}

int kb_thesis_accuracy(kb_model_kind kind, int dial_flexion, int dial_extension, const char *cadence,
                       double *me, double *rmse, double *r2)
{
    struct kb_acc_ctx c = {kb_model_name(kind), cadence, dial_flexion, dial_extension, me, rmse, r2};
    int rc = kb_thesis_scan("thesis-table3-4-accuracy.csv", kb_acc_row, &c);
    if (rc == KB_ENOENT)
        return kb_error(KB_ENOENT, "the thesis has no %s accuracy for F%03dE%03d %s", kb_model_name(kind),
                        dial_flexion, dial_extension, cadence);
    return rc;
}
