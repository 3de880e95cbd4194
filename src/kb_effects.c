/* kb_effects.c — names of the effects, from the one list in kb_effects.h. */
#include "kb_effects.h"

#include <math.h>
#include <string.h>

#include "kb_error.h"

#define KB_X_NAME(id, name, w) [KB_EFFECT_##id] = #name,
static const char *const names[KB_EFFECT_COUNT] = {KB_EFFECT_LIST(KB_X_NAME)};
#undef KB_X_NAME
#define KB_X_WORLD(id, name, w) [KB_EFFECT_##id] = w,
static const unsigned char in_world[KB_EFFECT_COUNT] = {KB_EFFECT_LIST(KB_X_WORLD)};
#undef KB_X_WORLD

const char *kb_effect_name(kb_effect e)
{
    return (unsigned)e < KB_EFFECT_COUNT ? names[e] : "unknown";
}

int kb_effect_parse(const char *name, kb_effect *out)
{
    for (int e = 0; e < KB_EFFECT_COUNT; e++)
        if (!strcmp(name, names[e])) {
            *out = (kb_effect)e;
            return KB_OK;
        }
    return kb_error(KB_EINVAL, "unknown effect '%s'", name);
}

int kb_effect_in_world(kb_effect e)
{
    return (unsigned)e < KB_EFFECT_COUNT && in_world[e];
}

double kb_dahl_step(double w, double dx, double rho)
{
    double sgn = dx > 0 ? 1.0 : dx < 0 ? -1.0 : 0.0;
    return sgn == 0 ? w : sgn + (w - sgn) * exp(-rho * fabs(dx));
}
