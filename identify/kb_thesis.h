/* kb_thesis.h — the thesis's own Tables 1-4 (CSV copies of shared/data: Tables 1, 3
 * and 4 shipped in identify/data, Table 2 compiled into the library from src/data), for
 * `identify --compare-thesis` and the recovery test. Program-side helper: it prints
 * nothing and returns kb status codes. */
#ifndef KB_THESIS_H
#define KB_THESIS_H

#include "kb_model.h"

/* Coefficients per phase [c, k, f] of thesis Table 1 (2-phase) or 2 (4-phase) for a
 * dial setting. KB_ENOENT when the table has no such setting. */
int kb_thesis_coef(kb_model_kind kind, int dial_flexion, int dial_extension, double *coef);

/* ME [N], RMSE [N], R² [%] of thesis Table 3 (2-phase) or 4 (4-phase). */
int kb_thesis_accuracy(kb_model_kind kind, int dial_flexion, int dial_extension, const char *cadence,
                       double *me, double *rmse, double *r2);

#endif
