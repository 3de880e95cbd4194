/* Run quality and derived results of a campaign file (kb_campaign.h). */
#include "kb_campaign.h"
#include "kb_error.h"
#include "kb_h5.h"
#include "kb_names.h"

#include <hdf5.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Optional attributes: absent (or not a single number / string) reads as -1 / "". The
 * readers are kb_h5's; only the absence is not an error here. */
static long long attr_int(hid_t g, const char *name)
{
    long long v = -1;
    if (kb_h5_attr_exists(g, name) && kb_h5_attr_get_int(g, name, &v, name) != KB_OK)
        v = -1;
    return v;
}

static void attr_str(hid_t g, const char *name, char *buf, size_t len)
{
    buf[0] = '\0';
    if (kb_h5_attr_exists(g, name) && kb_h5_attr_get_string(g, name, buf, len, name) != KB_OK)
        buf[0] = '\0';
}

int kb_run_quality_read(kb_file *f, size_t i, kb_run_quality *q)
{
    kb_run *r = NULL;
    const char *id = kb_file_run_name(f, i);
    char path[KB_RUN_ID_MAX + 8];
    int rc;
    memset(q, 0, sizeof *q);
    if (!id)
        return kb_error(KB_ENOENT, "no run %zu", i);
    if ((rc = kb_file_read_run(f, id, &r)))
        return rc;
    q->info = r->info;
    q->n = r->n;
    q->duration_s = r->n ? r->time[r->n - 1] - r->time[0] : 0;
    for (size_t k = 0; k < r->n; k++) {
        q->flag_late += (r->flags[k] & KB_FLAG_LATE) != 0;
        q->flag_gap += (r->flags[k] & KB_FLAG_GAP) != 0;
        q->flag_interlock += (r->flags[k] & KB_FLAG_INTERLOCK) != 0;
    }
    kb_run_free(r);
    snprintf(path, sizeof path, "/runs/%s", id);
    hid_t g = H5Gopen2((hid_t)kb_file_hid(f), path, H5P_DEFAULT);
    if (g < 0)
        return kb_error(KB_ENOENT, "run %s: cannot open its group", id);
    q->late = attr_int(g, "late_samples");
    q->missed = attr_int(g, "missed_slots");
    q->gaps = attr_int(g, "gaps");
    q->planned = attr_int(g, "planned_samples");
    attr_str(g, "stop_reason", q->stop_reason, sizeof q->stop_reason);
    attr_str(g, "imported_columns", q->imported_columns, sizeof q->imported_columns);
    rc = kb_meta_read((long long)g, &q->meta);
    H5Gclose(g);
    return rc ? kb_error_prefix(rc, "run %s: ", id) : KB_OK;
}

void kb_run_quality_clear(kb_run_quality *q)
{
    kb_meta_free(q->meta);
    q->meta = NULL;
}

typedef struct names {
    size_t n;
    char (*v)[128];
} names;

static herr_t collect(hid_t g, const char *name, const H5L_info_t *li, void *data)
{
    names *nm = data;
    H5O_info_t oi;
    if (H5Oget_info_by_name(g, name, &oi, H5P_DEFAULT) < 0 || oi.type != H5O_TYPE_GROUP)
        return 0;
    void *p = realloc(nm->v, (nm->n + 1) * sizeof *nm->v);
    if (!p)
        return -1;
    nm->v = p;
    snprintf(nm->v[nm->n++], sizeof nm->v[0], "%s", name);
    return 0;
}

/* Results saved from the same runs with the same recorded hash (identify --save writes
 * 2phase and 4phase from one read of the data) have the same answer: take an earlier
 * result's instead of reading and hashing all those runs again. */
static int same_as_earlier(kb_result *res, size_t i)
{
    for (size_t j = 0; j < i; j++)
        if (res[j].has_prov && !strcmp(res[j].prov.data_runs, res[i].prov.data_runs) &&
            !strcmp(res[j].prov.data_sha256, res[i].prov.data_sha256)) {
            res[i].same = res[j].same;
            memcpy(res[i].why, res[j].why, sizeof res[i].why);
            return 1;
        }
    return 0;
}

int kb_results_list(kb_file *f, const char *group, kb_result **out, size_t *n)
{
    hid_t fid = (hid_t)kb_file_hid(f);
    names nm = {0, NULL};
    int rc = KB_OK;
    *out = NULL;
    *n = 0;
    if (H5Lexists(fid, group, H5P_DEFAULT) <= 0)
        return KB_OK;
    hid_t g = H5Gopen2(fid, group, H5P_DEFAULT);
    if (g < 0 || H5Literate(g, H5_INDEX_NAME, H5_ITER_INC, NULL, collect, &nm) < 0) {
        if (g >= 0)
            H5Gclose(g);
        free(nm.v);
        return kb_error(KB_EFORMAT, "/%s: cannot list its groups", group);
    }
    /* a result's name is shown and exported (the C comment of an export): a name */
    for (size_t i = 0; i < nm.n && rc == KB_OK; i++)
        if ((rc = kb_name_check(KB_NAME_GROUP, nm.v[i])))
            kb_error_prefix(rc, "/%s: ", group);
    kb_result *res = rc ? NULL : calloc(nm.n ? nm.n : 1, sizeof *res);
    for (size_t i = 0; res && i < nm.n && rc == KB_OK; i++) {
        kb_result *r = &res[i];
        snprintf(r->path, sizeof r->path, "/%s/%s", group, nm.v[i]);
        hid_t o = H5Gopen2(g, nm.v[i], H5P_DEFAULT);
        attr_str(o, "model", r->kind, sizeof r->kind);
        if (!r->kind[0])
            attr_str(o, "base_model", r->kind, sizeof r->kind);
        attr_str(o, "created", r->created, sizeof r->created);
        H5Gclose(o);
        rc = kb_prov_read(f, r->path, &r->prov, &r->has_prov);
        if (rc == KB_OK && r->has_prov && !same_as_earlier(res, i))
            rc = kb_prov_check(f, &r->prov, &r->same, r->why, sizeof r->why);
    }
    H5Gclose(g);
    free(nm.v);
    if (rc && !res)
        return rc;
    if (!res)
        return kb_error(KB_ENOMEM, "out of memory");
    if (rc) {
        free(res);
        return rc;
    }
    *out = res;
    *n = nm.n;
    return KB_OK;
}
