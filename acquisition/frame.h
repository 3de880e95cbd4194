/* frame.h — parts of kneebench-frame shared between its server (frame.c) and its
 * campaign generator (frame_gen.c). */
#ifndef KB_FRAME_PROG_H
#define KB_FRAME_PROG_H

#include "kb_plan.h"
#include "kb_world.h"

/* The small stand-in plan used when --generate has no --plan. */
int kb_frame_builtin_plan(int cycles, kb_plan **out);
/* Record every run of the plan through a lockstep kb_emu into a SPEC §5 file. */
int kb_frame_generate(const kb_world_params *wp, const kb_plan *plan, const char *out_path);

#endif
