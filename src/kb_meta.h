/* kb_meta.h — what was tested: specimen and test metadata of a campaign file (format
 * version 2; kneebench-file(5), section /metadata).
 *
 * Stored as plain HDF5 attributes in two groups, /metadata/specimen and /metadata/test
 * (h5py: f["metadata/specimen"].attrs["serial"]), so any HDF5 tool reads them. A run
 * may carry its own /runs/RUN/metadata/{specimen,test} (import keeps a frame-software
 * export's header lines there). Known keys have a type and, where they have one, their
 * unit in the name (SI, like /geometry's ac_m); any other key is allowed and stored as
 * a string. Version-1 files simply have no /metadata: reading gives an empty set.
 */
#ifndef KB_META_H
#define KB_META_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

#define KB_META_KEY_MAX 64
#define KB_META_VALUE_MAX 1024

typedef enum { KB_META_STRING, KB_META_NUMBER } kb_meta_type;

/* One known key: its section ("specimen" | "test"), type, unit ("" when none) and what
 * it means (kneebench-file(5) prints this table). */
typedef struct kb_meta_known {
    const char *section, *key;
    kb_meta_type type;
    const char *unit, *doc;
} kb_meta_known;

/* The known keys, in documentation order. */
const kb_meta_known *kb_meta_known_keys(size_t *n);
/* The known key named `key`, or NULL. */
const kb_meta_known *kb_meta_known_find(const char *key);

typedef struct kb_meta kb_meta;

kb_meta *kb_meta_new(void);
void kb_meta_free(kb_meta *m);

/* Set section/key to value (text). section NULL or "": the known key's section, "test"
 * for free keys. A known number key must parse as a finite number; a key must be
 * 1..63 characters of letters, digits, '_', '-', '.' starting with a letter; a value
 * at most 1023 bytes. Setting a key again replaces it. Errors name the key. */
int kb_meta_set(kb_meta *m, const char *section, const char *key, const char *value);
/* "KEY=VALUE" or "SECTION.KEY=VALUE" (the --meta option). */
int kb_meta_set_kv(kb_meta *m, const char *kv);
/* Copy every entry of src into m (src wins on a key both have). */
int kb_meta_merge(kb_meta *m, const kb_meta *src);

size_t kb_meta_count(const kb_meta *m);
/* Entry i: section, key, value as text (numbers in %.17g), type. */
const char *kb_meta_section(const kb_meta *m, size_t i);
const char *kb_meta_key(const kb_meta *m, size_t i);
const char *kb_meta_value(const kb_meta *m, size_t i);
kb_meta_type kb_meta_entry_type(const kb_meta *m, size_t i);
/* Value of section/key (section NULL: any section), or NULL when absent. */
const char *kb_meta_get(const kb_meta *m, const char *section, const char *key);
/* A number value: KB_ENOENT when absent, KB_EFORMAT when not a number. */
int kb_meta_get_double(const kb_meta *m, const char *section, const char *key, double *v);

/* Write m under the HDF5 object loc (the file: /metadata; a run group: its
 * metadata subgroup), creating the groups, replacing keys already there. */
int kb_meta_write(long long loc, const kb_meta *m);
/* Read loc's metadata group (absent: an empty set, KB_OK). Attributes written by other
 * tools are accepted as strings or numbers (a number array or other class is refused
 * naming the attribute). */
int kb_meta_read(long long loc, kb_meta **out);

/* The physical bounds a diagnosis may use from a campaign file (its root id):
 * moving_mass_kg and stroke_m from /metadata/specimen, NaN when not given. */
int kb_meta_physical_bounds(long long fid, double *moving_mass_kg, double *stroke_m);

#ifdef __cplusplus
}
#endif
#endif
