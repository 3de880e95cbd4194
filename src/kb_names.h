/* kb_names.h — names are data, never code (kneebench-file(5), NAMES).
 *
 * A run id, a cadence, a joint or a campaign file name ends up in generated C, in
 * OpenSim and MuJoCo XML, in CSV files and on the operator's terminal. Two rules keep
 * it from changing what those outputs mean:
 *
 *  1. Identifiers are validated, once, by kb_name_check: what the user gives (import
 *     --run, export --joint) and what a file holds (run group names, cadence, status,
 *     /models and /diagnoses names, fit_runs) alike. The character set is
 *     [A-Za-z0-9._-], 1 to a length per kind, not starting with '-' or '.' (so never
 *     with a spreadsheet's formula characters = + - @, never an option, never a hidden
 *     file or an HDF5 "." link). A run id from a file name such as O-ring_5bar_a is one.
 *  2. Everything else (metadata values, provenance command lines, file paths, stop
 *     reasons) is free text and goes out through the one escaper of the output's
 *     language below; identifiers go through it too, as a second line of defence.
 *
 * Why our own: no Debian C library has them. GLib's g_markup_escape_text does XML
 * text and attributes but would bring GLib for one call; nothing escapes C comments,
 * CSV formula cells or terminal text. They are a few lines each, tested row by row in
 * tests/test_names.c against every attack of issue 20.
 *
 * "Unsafe" below, for every escaper: a C0 control (0x00-0x1f), DEL, a C1 control
 * (U+0080-U+009F, e.g. the 8-bit CSI), a byte that is not part of valid UTF-8, and the
 * Unicode controls that reorder or hide text (U+061C, U+200B-U+200F, U+2028-U+202E,
 * U+2060-U+2069, U+FEFF: "Trojan Source"). Valid UTF-8 other than these is kept.
 *
 * Every escaper has the snprintf contract: it writes at most len bytes including the
 * NUL (none when len is 0), returns the length the whole escaped text needs (without
 * the NUL), and when the buffer is short it stops before an escape it cannot finish, so
 * a cut output is still safe (never half an entity, never a lone backslash).
 */
#ifndef KB_NAMES_H
#define KB_NAMES_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef enum kb_name_kind {
    KB_NAME_RUN,        /* run id: F090E000_normal, O-ring_5bar_a (1..63 characters) */
    KB_NAME_CADENCE,    /* slow, normal, fast, or an import's own (1..15) */
    KB_NAME_STATUS,     /* complete, aborted, incomplete (1..15) */
    KB_NAME_GROUP,      /* a saved result: /models/NAME, /diagnoses/NAME (1..63) */
    KB_NAME_COORDINATE, /* the OpenSim coordinate of an export (1..63) */
    KB_NAME_JOINT       /* the MuJoCo hinge joint of an export (1..63) */
} kb_name_kind;

/* What a kind is called in messages ("run id") and its longest length in bytes. */
const char *kb_name_kind_text(kb_name_kind kind);
size_t kb_name_max(kb_name_kind kind);

/* KB_OK when name is an identifier of this kind; otherwise KB_EFORMAT (bad input data,
 * exit 3) with a message that shows the name escaped for a terminal and names the
 * first offending character and its position (1-based byte offset):
 *   run id 'a,b': character ',' at position 2 is not allowed (...)
 * or says it is empty or too long. name NULL counts as empty. */
int kb_name_check(kb_name_kind kind, const char *name);

/* The same for a comma-separated list of run ids (fit_runs, provenance_data_runs):
 * every element checked, none empty; an empty list is allowed. */
int kb_name_check_list(kb_name_kind kind, const char *list);

/* An escaper: see the contract above. */
typedef size_t (*kb_escaper)(char *dst, size_t len, const char *src);

/* Text inside a C block comment. No "*" and "/" ever touch, in the text or with what
 * is around it: "*" "/" become "* /", "/" "*" become "/ *", and a "*" or "/" at either
 * end is padded with a space. Unsafe bytes, newlines included, become the text \xNN,
 * so a name is one line of comment. */
size_t kb_esc_c_comment(char *dst, size_t len, const char *src);
/* The inside of a C string literal whose value is src, byte for byte: \" \\ \? (no
 * trigraph), printable ASCII kept, every other byte as a three-digit octal escape
 * (never \x: it would swallow a following hex digit). Pure ASCII out. */
size_t kb_esc_c_string(char *dst, size_t len, const char *src);
/* XML 1.0 character data: & < > as entities, tab and newline kept, carriage return as
 * &#13; (a parser would turn it into a newline); other unsafe bytes as the text \xNN
 * (XML 1.0 cannot carry C0 controls at all). */
size_t kb_esc_xml_text(char *dst, size_t len, const char *src);
/* An XML attribute value, between single or double quotes: as text, plus " ' as
 * entities and tab, newline, carriage return as character references (attribute
 * normalisation would turn them into spaces). */
size_t kb_esc_xml_attr(char *dst, size_t len, const char *src);
/* Text inside an XML comment: no "--" (a space between two dashes), no "-" at either
 * end (padded with a space, so it cannot join the comment's own "<!--" or "-->");
 * unsafe bytes as the text \xNN. */
size_t kb_esc_xml_comment(char *dst, size_t len, const char *src);
/* One CSV field (RFC 4180) that a spreadsheet shows as the text it is: a field that
 * starts with = + - @ tab or carriage return gets a leading ' (OWASP's formula
 * neutralisation; the cell then reads as text), and a field with a comma, a double
 * quote, a carriage return or a newline is quoted with its quotes doubled. Otherwise
 * byte for byte. For text cells only: numbers are printed as numbers. */
size_t kb_esc_csv(char *dst, size_t len, const char *src);
/* Text inside a "#" comment line of a CSV file: nothing in it may end the cell or the
 * line, so , " CR LF and the unsafe bytes become the text \xNN and the line stays one
 * cell that starts with "#". */
size_t kb_esc_csv_comment(char *dst, size_t len, const char *src);
/* Text for a terminal or a log: unsafe bytes (ESC, CSI, BEL, CR, newline, ...) as the
 * text \xNN, everything else kept (valid UTF-8 included). */
size_t kb_esc_term(char *dst, size_t len, const char *src);

/* src escaped by esc in a new string (malloc'd; free it), NULL when out of memory.
 * src NULL counts as "". */
char *kb_esc_dup(kb_escaper esc, const char *src);

#ifdef __cplusplus
}
#endif
#endif
