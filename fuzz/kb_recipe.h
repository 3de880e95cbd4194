/* kb_recipe.h — reading a fuzz input as a recipe, for the structure-aware HDF5 harnesses
 * (fuzz_h5struct, fuzz_h5plan): each byte is one draw, and a draw of 0, as well as an
 * input used up, means "the valid choice", so the empty input builds a valid file and
 * each byte is one deviation from it. How a harness turns draws into values is its own
 * (each has its take_value); the draw itself and the dataset types drawn from are
 * shared here. */
#ifndef KB_RECIPE_H
#define KB_RECIPE_H

#include <hdf5.h>
#include <stddef.h>
#include <stdint.h>

typedef struct {
    const uint8_t *p;
    size_t n;
} src;

/* The next byte (0 once the input is used up), modulo mod unless mod is 0. */
static inline unsigned take(src *s, unsigned mod)
{
    unsigned v = 0;
    if (s->n) {
        v = *s->p++;
        s->n--;
    }
    return mod ? v % mod : v;
}

/* The file types a dataset or attribute may be given. */
enum { T_F64, T_F32, T_I32, T_U16, T_I8, T_STR, T_N };

static inline hid_t file_type(int t)
{
    switch (t) {
    case T_F64: return H5Tcopy(H5T_IEEE_F64LE);
    case T_F32: return H5Tcopy(H5T_IEEE_F32LE);
    case T_I32: return H5Tcopy(H5T_STD_I32LE);
    case T_U16: return H5Tcopy(H5T_STD_U16LE);
    case T_I8: return H5Tcopy(H5T_STD_I8LE);
    default: {
        hid_t st = H5Tcopy(H5T_C_S1);
        H5Tset_size(st, 8);
        return st;
    }
    }
}

#endif
