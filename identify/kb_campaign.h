/* kb_campaign.h — what `kneebench info` and `kneebench report` both show about a
 * campaign file: each run's acquisition quality and the derived results (/models,
 * /diagnoses) with their provenance and whether their data still matches. Program
 * side (identify/), on top of kb_file, kb_meta and kb_prov. */
#ifndef KB_CAMPAIGN_H
#define KB_CAMPAIGN_H

#include <stddef.h>

#include "kb_file.h"
#include "kb_meta.h"
#include "kb_prov.h"

typedef struct kb_run_quality {
    kb_run_info info;
    size_t n;                 /* samples */
    double duration_s;
    long long late, missed, gaps, planned; /* recorder counters; -1 when not recorded (imports) */
    size_t flag_late, flag_gap, flag_interlock; /* samples with each flag bit */
    char stop_reason[256];
    char imported_columns[512];
    kb_meta *meta;            /* the run's own metadata (imports), possibly empty */
} kb_run_quality;

/* Quality of run i (kb_file_run_name order); free with kb_run_quality_clear. */
int kb_run_quality_read(kb_file *f, size_t i, kb_run_quality *q);
void kb_run_quality_clear(kb_run_quality *q);

typedef struct kb_result {
    char path[160];           /* "/models/4phase" */
    char kind[32];            /* its "model" or "base_model" attribute */
    char created[40];
    int has_prov, same;       /* provenance present; data still matches */
    char why[256];            /* what changed, when !same */
    kb_prov prov;
} kb_result;

/* The groups under /models or /diagnoses (group = "models" | "diagnoses"), each with its
 * provenance checked against the data now in the file. *out: malloc'd array. */
int kb_results_list(kb_file *f, const char *group, kb_result **out, size_t *n);

#endif
