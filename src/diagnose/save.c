/* save.c — a diagnosis written into its campaign file, under /diagnoses/<name>. */
#include <hdf5.h>
#include <hdf5_hl.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"
#include "kb_error.h"
#include "kb_extended.h"
#include "kb_h5.h"

/* The summary attributes of diagnosis group g: the model, when, how, the causes found. */
static int save_summary(hid_t g, const kb_diag_report *rep)
{
    char created[40], list[512] = "";
    int rc;

    kb_h5_now_iso8601(created, sizeof created);
    for (size_t i = 0; i < rep->ncauses; i++) {
        size_t u = strlen(list);
        snprintf(list + u, sizeof list - u, "%s%s", i ? "," : "", kb_effect_name(rep->causes[i].effect));
    }
    if ((rc = kb_h5_attr_set_string(g, "base_model", kb_model_name(rep->model))) ||
        (rc = kb_h5_attr_set_string(g, "created", created)) ||
        (rc = kb_h5_attr_set_string(g, "velocity_method", rep->velocity_method)) ||
        (rc = kb_h5_attr_set_string(g, "heldout", rep->heldout_desc)) ||
        (rc = kb_h5_attr_set_int(g, "n_causes", (long long)rep->ncauses)) ||
        (rc = kb_h5_attr_set_string(g, "causes", list)) ||
        (rc = kb_h5_attr_set_double(g, "heldout_rmse_before", rep->before.heldout.rmse)) ||
        (rc = kb_h5_attr_set_double(g, "heldout_rmse_after", rep->after.heldout.rmse)))
        return rc;
    return KB_OK;
}

/* The group causes/<k>_<effect> of each cause under g, with its parameters. */
static int save_causes(hid_t g, const char *name, const kb_diag_report *rep)
{
    int rc = KB_OK;
    hid_t cg = H5Gcreate2(g, "causes", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);

    if (cg < 0)
        return kb_h5_fail(KB_EIO, "cannot create /diagnoses/%s/causes", name);
    for (size_t i = 0; i < rep->ncauses && !rc; i++) {
        const kb_diag_effect *e = &rep->causes[i];
        char gn[64];
        snprintf(gn, sizeof gn, "%zu_%s", i + 1, kb_effect_name(e->effect));
        hid_t eg = H5Gcreate2(cg, gn, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
        if (eg < 0) {
            rc = kb_h5_fail(KB_EIO, "cannot create cause group %s", gn);
            break;
        }
        rc = kb_h5_attr_set_string(eg, "effect", kb_effect_name(e->effect));
        if (!rc)
            rc = kb_h5_attr_set_double(eg, "gain", e->gain);
        if (!rc)
            rc = kb_h5_attr_set_double(eg, "p_value", e->p_value);
        if (!rc)
            rc = kb_h5_attr_set_string(eg, "detail", e->detail);
        for (int k = 0; k < e->nparam && !rc; k++) {
            char an[40];
            rc = kb_h5_attr_set_double(eg, e->param[k].name, e->param[k].value);
            snprintf(an, sizeof an, "%s_se", e->param[k].name);
            if (!rc)
                rc = kb_h5_attr_set_double(eg, an, e->param[k].se);
        }
        H5Gclose(eg);
    }
    H5Gclose(cg);
    return rc;
}

/* The per-run datasets under g: run_id, role and the before_/after_ metrics (NaN for
 * an unused run). */
static int save_runs(hid_t g, const kb_diag_report *rep)
{
    static const char *const names[6] = {"before_ME", "before_RMSE", "before_R2", "after_ME", "after_RMSE", "after_R2"};
    static const char *const units[6] = {"N", "N", "%", "N", "N", "%"};
    size_t n = rep->nruns;
    double *v[6] = {NULL};
    char *ids = calloc(n ? n : 1, KB_RUN_ID_MAX), *roles = calloc(n ? n : 1, 12);
    int ok = ids && roles, rc;

    for (int k = 0; k < 6; k++)
        ok = ok && (v[k] = malloc(sizeof(double) * (n ? n : 1)));
    if (!ok) {
        free(ids);
        free(roles);
        for (int k = 0; k < 6; k++)
            free(v[k]);
        return kb_error(KB_ENOMEM, "diagnose save: out of memory");
    }
    for (size_t i = 0; i < n; i++) {
        const kb_diag_run *R = &rep->runs[i];
        int used = strcmp(R->role, "unused") != 0;
        snprintf(ids + i * KB_RUN_ID_MAX, KB_RUN_ID_MAX, "%s", R->id);
        snprintf(roles + i * 12, 12, "%s", R->role);
        v[0][i] = used ? R->before.me : NAN;
        v[1][i] = used ? R->before.rmse : NAN;
        v[2][i] = used ? R->before.r2_pct : NAN;
        v[3][i] = used ? R->after.me : NAN;
        v[4][i] = used ? R->after.rmse : NAN;
        v[5][i] = used ? R->after.r2_pct : NAN;
    }
    hid_t st = H5Tcopy(H5T_C_S1), st2 = H5Tcopy(H5T_C_S1);
    H5Tset_size(st, KB_RUN_ID_MAX);
    H5Tset_strpad(st, H5T_STR_NULLTERM);
    H5Tset_size(st2, 12);
    H5Tset_strpad(st2, H5T_STR_NULLTERM);
    rc = kb_h5_write_1d(g, "run_id", st, st, n, ids, NULL, 0);
    if (!rc)
        rc = kb_h5_write_1d(g, "role", st2, st2, n, roles, NULL, 0);
    for (int k = 0; k < 6 && !rc; k++)
        rc = kb_h5_write_1d(g, names[k], H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE, n, v[k], units[k], 0);
    H5Tclose(st);
    H5Tclose(st2);
    free(ids);
    free(roles);
    for (int k = 0; k < 6; k++)
        free(v[k]);
    return rc;
}

/* /diagnoses/<name>: attributes base_model, created, velocity_method, heldout,
 * n_causes, causes (comma-separated names); a group causes/<k>_<effect> per cause with
 * attributes effect, gain, p_value, detail and one attribute per parameter (SI) plus
 * <name>_se; datasets per run: run_id (strings, in file order), role, and
 * before_/after_ ME, RMSE, R2; the extended model in a group extended (kb_ext_write:
 * base coefficients refitted per dial setting, effects, switch constants). Plain attributes and 1-D datasets: h5py and MATLAB
 * read them without kneebench. An earlier diagnosis of that name is replaced. */
int kb_diag_save(kb_file *f, const char *name, const kb_diag_report *rep)
{
    hid_t fid = (hid_t)kb_file_hid(f), top = -1, g = -1;
    int rc = KB_OK;

    kb_h5_quiet();
    if (!name || !*name || strchr(name, '/'))
        return kb_error(KB_EINVAL, "diagnosis name '%s': must be non-empty and without '/'", name ? name : "");
    if (H5Lexists(fid, "diagnoses", H5P_DEFAULT) > 0)
        top = H5Gopen2(fid, "diagnoses", H5P_DEFAULT);
    else
        top = H5Gcreate2(fid, "diagnoses", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    if (top < 0)
        return kb_h5_fail(KB_EIO, "cannot open or create /diagnoses");
    if (H5Lexists(top, name, H5P_DEFAULT) > 0 && H5Ldelete(top, name, H5P_DEFAULT) < 0)
        rc = kb_h5_fail(KB_EIO, "cannot replace /diagnoses/%s", name);
    else if ((g = H5Gcreate2(top, name, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT)) < 0)
        rc = kb_h5_fail(KB_EIO, "cannot create /diagnoses/%s", name);
    else if (!(rc = save_summary(g, rep)) && !(rc = save_causes(g, name, rep)) && !(rc = save_runs(g, rep))) {
        kb_ext_model m; /* what kneebench export needs (kb_extended.h) */
        if (!(rc = kb_ext_from_report(rep, &m)))
            rc = kb_ext_write(f, name, &m);
    }
    if (g >= 0)
        H5Gclose(g);
    if (top >= 0)
        H5Gclose(top);
    if (!rc && H5Fflush(fid, H5F_SCOPE_GLOBAL) < 0)
        rc = kb_h5_fail(KB_EIO, "cannot flush the diagnosis to the file");
    return rc;
}
