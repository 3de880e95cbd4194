/* Provenance of derived results (kb_prov.h). */
#include "kb_prov.h"
#include "kb_error.h"
#include "kb_h5.h"
#include "kb_names.h"

#include <math.h>
#include <stddef.h>
#include <nettle/sha2.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifndef PACKAGE_VERSION
#define PACKAGE_VERSION "unknown"
#endif
#ifndef KB_GIT_COMMIT
#define KB_GIT_COMMIT "unknown"
#endif

const char *kb_prov_software(void) { return "kneebench " PACKAGE_VERSION; }
const char *kb_prov_commit(void) { return KB_GIT_COMMIT[0] ? KB_GIT_COMMIT : "unknown"; }

/* Values in little-endian byte order, whatever the host's, so a hash computed on one
 * machine checks on another. Blocks of 512 values keep the update calls few. */
static void kb_prov_put_f64(struct sha256_ctx *c, const double *v, size_t n)
{
    uint8_t buf[8 * 512];
    for (size_t i = 0; i < n;) {
        size_t k = 0;
        for (; k < 512 && i < n; k++, i++) {
            uint64_t u;
            memcpy(&u, &v[i], 8);
            for (int b = 0; b < 8; b++)
                buf[8 * k + b] = (uint8_t)(u >> (8 * b));
        }
        sha256_update(c, 8 * k, buf);
    }
}

/* Integers little-endian: cycle (int32) and flags (uint16) widened to uint32 first. */
static void kb_prov_put_int(struct sha256_ctx *c, const int32_t *i32, const uint16_t *u16, size_t n)
{
    uint8_t buf[4 * 512];
    int width = i32 ? 4 : 2;
    for (size_t i = 0; i < n;) {
        size_t k = 0;
        for (; k < 512 && i < n; k++, i++) {
            uint32_t u = i32 ? (uint32_t)i32[i] : u16[i];
            for (int b = 0; b < width; b++)
                buf[(size_t)width * k + b] = (uint8_t)(u >> (8 * b));
        }
        sha256_update(c, (size_t)width * k, buf);
    }
}

static void kb_prov_put_run(struct sha256_ctx *c, const kb_run *r)
{
    uint8_t n8[8];
    uint64_t n = r->n;
    sha256_update(c, strlen(r->info.id) + 1, (const uint8_t *)r->info.id);
    for (int b = 0; b < 8; b++)
        n8[b] = (uint8_t)(n >> (8 * b));
    sha256_update(c, 8, n8);
    kb_prov_put_f64(c, r->time, r->n);
    kb_prov_put_f64(c, r->position_cmd, r->n);
    kb_prov_put_f64(c, r->position, r->n);
    kb_prov_put_f64(c, r->force, r->n);
    kb_prov_put_int(c, r->cycle, NULL, r->n);
    kb_prov_put_int(c, NULL, r->flags, r->n);
}

static void kb_prov_hex(struct sha256_ctx *c, char hex[KB_PROV_HEX])
{
    uint8_t d[SHA256_DIGEST_SIZE];
    sha256_digest(c, sizeof d, d);
    for (int i = 0; i < SHA256_DIGEST_SIZE; i++)
        snprintf(hex + 2 * i, 3, "%02x", d[i]);
}

int kb_prov_hash_runs(kb_file *f, const char *const *runs, size_t nruns, char hex[KB_PROV_HEX])
{
    struct sha256_ctx c;
    sha256_init(&c);
    for (size_t i = 0; i < nruns; i++) {
        kb_run *r = NULL;
        int rc = kb_file_read_run(f, runs[i], &r);
        if (rc)
            return rc;
        kb_prov_put_run(&c, r);
        kb_run_free(r);
    }
    kb_prov_hex(&c, hex);
    return KB_OK;
}

void kb_prov_hash_read(const kb_run *const *runs, size_t nruns, char hex[KB_PROV_HEX])
{
    struct sha256_ctx c;
    sha256_init(&c);
    for (size_t i = 0; i < nruns; i++)
        kb_prov_put_run(&c, runs[i]);
    kb_prov_hex(&c, hex);
}

/* Split a comma list into an array of pointers into a copy (free both with free()). */
static int kb_prov_split(const char *csv, char **copy, const char ***ids, size_t *n)
{
    size_t cap = 1;
    for (const char *c = csv; *c; c++)
        cap += *c == ',';
    *copy = strdup(csv);
    *ids = malloc(cap * sizeof **ids);
    *n = 0;
    if (!*copy || !*ids) {
        free(*copy);
        free(*ids);
        return kb_error(KB_ENOMEM, "out of memory");
    }
    char *save = NULL;
    for (char *t = strtok_r(*copy, ",", &save); t; t = strtok_r(NULL, ",", &save))
        (*ids)[(*n)++] = t;
    return KB_OK;
}

int kb_prov_hash_list(kb_file *f, const char *runs_csv, char hex[KB_PROV_HEX])
{
    char *copy;
    const char **ids;
    size_t n;
    int rc = kb_prov_split(runs_csv, &copy, &ids, &n);
    if (rc)
        return rc;
    rc = kb_prov_hash_runs(f, ids, n, hex);
    free(ids);
    free(copy);
    return rc;
}

/* argv as a shell would need it typed again: words with anything but safe characters
 * in single quotes. */
static void kb_prov_quote(char *out, size_t len, int argc, char *const *argv)
{
    size_t o = 0;
    out[0] = '\0';
    for (int i = 0; i < argc && o + 4 < len; i++) {
        const char *a = argv[i];
        int plain = *a != '\0';
        for (const char *c = a; *c; c++)
            if (!strchr("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-./=:,+@%", *c))
                plain = 0;
        if (i)
            out[o++] = ' ';
        if (!plain)
            out[o++] = '\'';
        for (const char *c = a; *c && o + 6 < len; c++) {
            if (*c == '\'' && !plain) {
                memcpy(out + o, "'\\''", 4);
                o += 4;
            } else
                out[o++] = *c;
        }
        if (!plain)
            out[o++] = '\'';
        out[o] = '\0';
    }
}

/* Everything of kb_prov_init but the hash; run i's id is ids[i], or runs[i]->info.id. */
static int kb_prov_fill(kb_prov *p, const char *const *ids, const kb_run *const *runs, size_t nruns, int argc,
                        char *const *argv)
{
    size_t o = 0;
    memset(p, 0, sizeof *p);
    for (size_t i = 0; i < nruns; i++) {
        int w = snprintf(p->data_runs + o, sizeof p->data_runs - o, "%s%s", i ? "," : "",
                         ids ? ids[i] : runs[i]->info.id);
        if (w < 0 || (size_t)w >= sizeof p->data_runs - o)
            return kb_error(KB_ERANGE, "provenance: the run list is longer than %zu characters",
                            sizeof p->data_runs - 1);
        o += (size_t)w;
    }
    snprintf(p->software, sizeof p->software, "%s", kb_prov_software());
    snprintf(p->git_commit, sizeof p->git_commit, "%s", kb_prov_commit());
    kb_prov_quote(p->command_line, sizeof p->command_line, argc, argv);
    kb_h5_now_iso8601(p->created, sizeof p->created);
    return KB_OK;
}

int kb_prov_init(kb_prov *p, kb_file *f, const char *const *runs, size_t nruns, int argc, char *const *argv)
{
    int rc = kb_prov_fill(p, runs, NULL, nruns, argc, argv);
    return rc ? rc : kb_prov_hash_runs(f, runs, nruns, p->data_sha256);
}

int kb_prov_init_read(kb_prov *p, const kb_run *const *runs, size_t nruns, int argc, char *const *argv)
{
    int rc = kb_prov_fill(p, NULL, runs, nruns, argc, argv);
    if (rc == KB_OK)
        kb_prov_hash_read(runs, nruns, p->data_sha256);
    return rc;
}

void kb_prov_set_method(kb_prov *p, const kb_switch_params *sw, const char *preset, const char *velocity_method)
{
    if (sw) {
        p->has_switches = 1;
        p->sw = *sw;
    }
    snprintf(p->switch_preset, sizeof p->switch_preset, "%s", preset ? preset : "");
    snprintf(p->velocity_method, sizeof p->velocity_method, "%s", velocity_method ? velocity_method : "");
}

/* The string attributes, one table for writing and reading. */
#define KB_PROV_STR(name, field) {"provenance_" name, offsetof(kb_prov, field), sizeof(((kb_prov *)0)->field)}
static const struct {
    const char *name;
    size_t off, size;
} kb_prov_strs[] = {
    KB_PROV_STR("data_sha256", data_sha256), KB_PROV_STR("data_runs", data_runs),
    KB_PROV_STR("software", software),       KB_PROV_STR("git_commit", git_commit),
    KB_PROV_STR("command_line", command_line), KB_PROV_STR("created", created),
    KB_PROV_STR("switch_preset", switch_preset), KB_PROV_STR("velocity_method", velocity_method),
};
#define KB_PROV_DBL(name, field) {"provenance_" name, offsetof(kb_switch_params, field)}
static const struct {
    const char *name;
    size_t off;
} kb_prov_dbls[] = {
    KB_PROV_DBL("v0_m_per_s", v0),       KB_PROV_DBL("x0_m", x0),
    KB_PROV_DBL("x_hy_m", x_hy),         KB_PROV_DBL("k_set_per_s", k_set),
    KB_PROV_DBL("k_reset_per_s", k_reset),
};
#define KB_NSTR (sizeof kb_prov_strs / sizeof kb_prov_strs[0])
#define KB_NDBL (sizeof kb_prov_dbls / sizeof kb_prov_dbls[0])

int kb_prov_write(kb_file *f, const char *path, const kb_prov *p)
{
    hid_t g = H5Oopen((hid_t)kb_file_hid(f), path, H5P_DEFAULT);
    int rc = KB_OK;
    if (g < 0)
        return kb_h5_fail(KB_ENOENT, "provenance: no %s", path);
    for (size_t i = 0; i < KB_NSTR && rc == KB_OK; i++)
        rc = kb_h5_attr_set_string(g, kb_prov_strs[i].name, (const char *)p + kb_prov_strs[i].off);
    for (size_t i = 0; i < KB_NDBL && rc == KB_OK && p->has_switches; i++)
        rc = kb_h5_attr_set_double(g, kb_prov_dbls[i].name, *(const double *)((const char *)&p->sw + kb_prov_dbls[i].off));
    H5Oclose(g);
    return rc ? kb_error_prefix(rc, "%s: ", path) : KB_OK;
}

int kb_prov_read(kb_file *f, const char *path, kb_prov *p, int *present)
{
    hid_t g = H5Oopen((hid_t)kb_file_hid(f), path, H5P_DEFAULT);
    int rc = KB_OK;
    memset(p, 0, sizeof *p);
    *present = 0;
    if (g < 0)
        return kb_h5_fail(KB_ENOENT, "provenance: no %s", path);
    if (kb_h5_attr_exists(g, "provenance_data_sha256") > 0) {
        *present = 1;
        for (size_t i = 0; i < KB_NSTR && rc == KB_OK; i++)
            if (kb_h5_attr_exists(g, kb_prov_strs[i].name) > 0)
                rc = kb_h5_attr_get_string(g, kb_prov_strs[i].name, (char *)p + kb_prov_strs[i].off,
                                           kb_prov_strs[i].size, path);
        p->has_switches = kb_h5_attr_exists(g, kb_prov_dbls[0].name) > 0;
        for (size_t i = 0; i < KB_NDBL && rc == KB_OK && p->has_switches; i++)
            rc = kb_h5_attr_get_double(g, kb_prov_dbls[i].name, (double *)((char *)&p->sw + kb_prov_dbls[i].off), path);
        /* the runs are names, read back like input; the rest is free text */
        if (rc == KB_OK && (rc = kb_name_check_list(KB_NAME_RUN, p->data_runs)))
            kb_error_prefix(rc, "%s: provenance_data_runs: ", path);
    }
    H5Oclose(g);
    return rc;
}

int kb_prov_check(kb_file *f, const kb_prov *p, int *same, char *why, size_t len)
{
    char *copy, hex[KB_PROV_HEX];
    const char **ids;
    size_t n;
    int rc = kb_prov_split(p->data_runs, &copy, &ids, &n);
    *same = 0;
    why[0] = '\0';
    if (rc)
        return rc;
    for (size_t i = 0; i < n; i++) {
        int found = 0;
        for (size_t j = 0; j < kb_file_nruns(f) && !found; j++)
            found = !strcmp(kb_file_run_name(f, j), ids[i]);
        if (!found) {
            snprintf(why, len, "run %s is no longer in the file", ids[i]);
            goto out;
        }
    }
    if ((rc = kb_prov_hash_runs(f, ids, n, hex)) != KB_OK)
        goto out;
    *same = !strcmp(hex, p->data_sha256);
    if (!*same)
        snprintf(why, len, "the data of its %zu run(s) changed since: sha256 was %.16s..., is now %.16s...", n,
                 p->data_sha256, hex);
out:
    free(ids);
    free(copy);
    return rc;
}
