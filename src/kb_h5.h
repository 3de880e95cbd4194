/* kb_h5.h — internal HDF5 helpers shared by the modules that read and write kneebench
 * files (kb_file, kb_plan, kb_record, models, diagnoses). Not a public header.
 *
 * Every helper returns a kb status and records a message naming the object; HDF5's
 * own error stack is silenced (the library never prints) and its innermost message
 * is appended to ours, so "No space left on device" reaches the user. */
#ifndef KB_H5_H
#define KB_H5_H

#include <hdf5.h>
#include <stddef.h>

/* Silence HDF5's automatic error printing (idempotent; call before any HDF5 use). */
void kb_h5_quiet(void);

/* kb_error() with HDF5's innermost error description appended. */
/* The longest 1-D dataset a reader accepts: a damaged file can claim any extent, and
 * allocating for it would be the failure. 1e8 samples are 77 h at the frame rate. */
#define KB_H5_MAX_LEN 100000000ULL

int kb_h5_fail(int status, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

/* H5Literate over group g in the order its links were created when the group tracks it
 * (our writers do: runs come in recording order), else by name (files of other tools,
 * e.g. h5py without track_order); the iteration's own return. */
herr_t kb_h5_iterate(hid_t g, H5L_iterate_t op, void *data);

/* Attributes. Strings are written variable-length UTF-8 (what h5py writes) and read
 * whether stored fixed- or variable-length. Numeric reads accept any integer or float
 * class (HDF5 converts) and refuse strings, naming `what` (e.g. "run X") on error. */
int kb_h5_attr_set_string(hid_t loc, const char *name, const char *value);
int kb_h5_attr_set_int(hid_t loc, const char *name, long long value);
int kb_h5_attr_set_double(hid_t loc, const char *name, double value);
int kb_h5_attr_get_string(hid_t loc, const char *name, char *buf, size_t len, const char *what);
int kb_h5_attr_get_int(hid_t loc, const char *name, long long *value, const char *what);
int kb_h5_attr_get_double(hid_t loc, const char *name, double *value, const char *what);
int kb_h5_attr_exists(hid_t loc, const char *name);

/* 1-D datasets. write: chunked, shuffle+deflate when compress, with a `units`
 * attribute when units is non-NULL. read: checks the dataset exists, is 1-D and of
 * type class want (H5T_FLOAT or H5T_INTEGER), converts to memtype, allocates *data
 * (free()). Messages name `what` and the dataset. */
int kb_h5_write_1d(hid_t loc, const char *name, hid_t memtype, hid_t filetype, size_t n,
                   const void *data, const char *units, int compress);
int kb_h5_read_1d(hid_t loc, const char *name, hid_t memtype, H5T_class_t want, size_t *n,
                  void **data, const char *what);

/* ISO 8601 UTC timestamp "2026-12-13T19:45:00Z" of now. */
void kb_h5_now_iso8601(char *buf, size_t len);

#endif
