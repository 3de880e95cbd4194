/* kb-plan-subset — keep only some dial settings of a plan (profiles.h5), so the tests
 * that record campaigns from it stay small:
 *     kb-plan-subset IN.h5 OUT.h5 F090E000 F180E090 ...
 * A dial setting is given as FxxxEyyy; all its cadences are kept, in plan order. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kb_error.h"
#include "kb_plan.h"

int main(int argc, char **argv)
{
    kb_plan *p = NULL;
    int rc;
    if (argc < 4) {
        fprintf(stderr, "usage: kb-plan-subset IN.h5 OUT.h5 FxxxEyyy...\n");
        return 2;
    }
    if ((rc = kb_plan_read(argv[1], &p))) {
        fprintf(stderr, "kb-plan-subset: %s\n", kb_strerror(rc));
        return 3;
    }
    size_t keep = 0, nall = p->nruns;
    kb_plan_run *runs = p->runs;
    for (size_t i = 0; i < nall; i++) {
        char key[16];
        snprintf(key, sizeof key, "F%03dE%03d", runs[i].dial_flexion, runs[i].dial_extension);
        int want = 0;
        for (int a = 3; a < argc; a++)
            if (!strcmp(argv[a], key))
                want = 1;
        if (want) {
            kb_plan_run t = runs[keep];
            runs[keep] = runs[i];
            runs[i] = t; /* the dropped one is still freed by kb_plan_free */
            keep++;
        }
    }
    if (keep == 0) {
        fprintf(stderr, "kb-plan-subset: no run of those dial settings\n");
        kb_plan_free(p);
        return 3;
    }
    p->nruns = keep;
    rc = kb_plan_write(argv[2], p);
    p->nruns = nall;
    kb_plan_free(p);
    if (rc) {
        fprintf(stderr, "kb-plan-subset: %s\n", kb_strerror(rc));
        return 1;
    }
    return 0;
}
