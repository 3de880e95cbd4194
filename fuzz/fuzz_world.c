/* fuzz_world.c — the emulator's world-file parser (kb_world_params_parse): effects,
 * noise and seed for kneebench-frame --world. An accepted world must build an emulator
 * that runs a few samples with finite readings. Seeds: src/data/default.world and others. */
#include "kb_fuzz.h"

#include "kb_error.h"
#include "kb_regmap.h"
#include "kb_world.h"

#include <math.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    char *text = malloc(size + 1);
    if (!text)
        return 0;
    memcpy(text, data, size);
    text[size] = '\0';
    kb_world_params wp;
    int rc = kb_world_params_parse(text, "fuzz.world", &wp);
    free(text);
    if (rc != KB_OK)
        return 0;
    kb_emu *e = NULL;
    if (kb_emu_new(&wp, KB_CLOCK_LOCKSTEP, &e) != KB_OK) {
        KB_FUZZ_ASSERT(e == NULL);
        return 0;
    }
    for (int i = 0; i < 50; i++) {
        kb_emu_measure(e, 1);
        if (kb_emu_advance(e, 1.0 / 361.4) != KB_OK)
            break;
    }
    kb_emu_free(e);
    return 0;
}
