/* Names are data, never code (kb_names.h): the one identifier check and the escaper of
 * each output language. Each escaper is a loop over the text that hands whole units
 * (a byte kept, an entity, an escape) to one writer, so the snprintf contract and the
 * "a cut text is still safe" rule live in one place. */
#include "kb_names.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kb_error.h"

/* ---- the identifier check ------------------------------------------------------------- */

/* legend: kind, what messages call it, longest length (the buffers that hold it) */
static const struct {
    kb_name_kind kind;
    const char *text;
    size_t max;
} kb_kinds[] = {
    {KB_NAME_RUN, "run id", 63},
    {KB_NAME_CADENCE, "cadence", 15},
    {KB_NAME_STATUS, "run status", 15},
    {KB_NAME_GROUP, "result name", 63},
    {KB_NAME_COORDINATE, "coordinate name", 63},
    {KB_NAME_JOINT, "joint name", 63},
};

const char *kb_name_kind_text(kb_name_kind kind)
{
    for (size_t i = 0; i < sizeof kb_kinds / sizeof kb_kinds[0]; i++)
        if (kb_kinds[i].kind == kind)
            return kb_kinds[i].text;
    return "name";
}

size_t kb_name_max(kb_name_kind kind)
{
    for (size_t i = 0; i < sizeof kb_kinds / sizeof kb_kinds[0]; i++)
        if (kb_kinds[i].kind == kind)
            return kb_kinds[i].max;
    return 63;
}

static int kb_name_char_ok(unsigned char c)
{
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '.' || c == '_' ||
           c == '-';
}

static size_t kb_utf8_seq(const unsigned char *s, unsigned *cp);
static int kb_unsafe_cp(unsigned cp);

/* The character at s for a message: 'c' when printable ASCII, U+XXXX when a valid
 * UTF-8 character that a terminal shows, otherwise the byte as '\xNN'. */
static void kb_name_show_char(const unsigned char *s, char *out, size_t len)
{
    unsigned cp;
    size_t k = *s >= 0x80 ? kb_utf8_seq(s, &cp) : 0;
    if (*s >= 0x20 && *s < 0x7f)
        snprintf(out, len, "'%c'", *s);
    else if (k && !kb_unsafe_cp(cp))
        snprintf(out, len, "U+%04X", cp);
    else
        snprintf(out, len, "'\\x%02x'", *s);
}

int kb_name_check(kb_name_kind kind, const char *name)
{
    const char *what = kb_name_kind_text(kind);
    static const char rule[] = "allowed: A-Z a-z 0-9 . _ -, not first '-' or '.'; kneebench-file(5), NAMES";
    char shown[160], ch[16];
    size_t n = name ? strlen(name) : 0, max = kb_name_max(kind);
    if (!n)
        return kb_error(KB_EFORMAT, "%s is empty (%s)", what, rule);
    /* the name as the message shows it: escaped for a terminal, cut if long */
    if (kb_esc_term(shown, sizeof shown - 4, name) >= sizeof shown - 4)
        strcat(shown, "...");
    for (size_t i = 0; i < n; i++) {
        const unsigned char *c = (const unsigned char *)name + i;
        if (kb_name_char_ok(*c) && !(i == 0 && (*c == '-' || *c == '.')))
            continue;
        kb_name_show_char(c, ch, sizeof ch);
        return kb_error(KB_EFORMAT, "%s '%s': character %s at position %zu is not allowed (%s)", what, shown, ch, i + 1,
                        rule);
    }
    if (n > max) /* after the characters: a long attack is better told by its first bad one */
        return kb_error(KB_EFORMAT, "%s '%s': %zu bytes, longer than the %zu a %s may have", what, shown, n, max, what);
    return KB_OK;
}

int kb_name_check_list(kb_name_kind kind, const char *list)
{
    char one[256];
    if (!list || !*list)
        return KB_OK;
    for (const char *p = list;;) {
        size_t k = strcspn(p, ",");
        int rc;
        if (k >= sizeof one)
            return kb_error(KB_EFORMAT, "in a list of %ss: one is %zu bytes, longer than the %zu a %s may have",
                            kb_name_kind_text(kind), k, kb_name_max(kind), kb_name_kind_text(kind));
        memcpy(one, p, k);
        one[k] = '\0';
        if ((rc = kb_name_check(kind, one)))
            return kb_error_prefix(rc, "in a list of %ss: ", kb_name_kind_text(kind));
        if (!p[k])
            return KB_OK;
        p += k + 1;
    }
}

/* ---- UTF-8 and the unsafe characters ---------------------------------------------- */

/* Length (2..4) of the valid UTF-8 sequence of a non-ASCII character at s, with its code
 * point; 0 when s does not start one: a stray continuation byte, an overlong form, a
 * surrogate, beyond U+10FFFF, or cut short by the NUL. */
static size_t kb_utf8_seq(const unsigned char *s, unsigned *cp)
{
    static const unsigned min[5] = {0, 0, 0x80, 0x800, 0x10000};
    size_t k = s[0] >= 0xc2 && s[0] <= 0xdf   ? 2
               : s[0] >= 0xe0 && s[0] <= 0xef ? 3
               : s[0] >= 0xf0 && s[0] <= 0xf4 ? 4
                                              : 0;
    if (!k)
        return 0;
    unsigned v = s[0] & (0x7f >> k);
    for (size_t i = 1; i < k; i++) {
        if ((s[i] & 0xc0) != 0x80)
            return 0;
        v = (v << 6) | (s[i] & 0x3f);
    }
    if (v < min[k] || v > 0x10ffff || (v >= 0xd800 && v <= 0xdfff))
        return 0;
    *cp = v;
    return k;
}

/* The characters no output may carry raw (kb_names.h): controls of either set, and
 * the ones that reorder or hide text on screen. */
static int kb_unsafe_cp(unsigned cp)
{
    return cp < 0x20 || (cp >= 0x7f && cp <= 0x9f) || cp == 0x61c || (cp >= 0x200b && cp <= 0x200f) ||
           (cp >= 0x2028 && cp <= 0x202e) || (cp >= 0x2060 && cp <= 0x2069) || cp == 0xfeff;
}

/* ---- the writer ----------------------------------------------------------------------- */

/* Units go whole or not at all. A measuring pass (d NULL) counts the length; a writing
 * pass that cannot hold everything keeps `keep` bytes back for the escaper's closing
 * (a CSV quote, a C comment's padding space), and after the first unit that does not
 * fit writes nothing more, so what is written is the whole text's prefix. */
typedef struct kb_out {
    char *d;
    size_t len, n, w, keep;
    int full;
    char last; /* the last byte of what is written (measuring: of the whole text) */
} kb_out;

static void kb_put(kb_out *o, const char *s, size_t k)
{
    o->n += k;
    if (!o->d) {
        o->last = k ? s[k - 1] : o->last;
        return;
    }
    if (o->full || o->w + k + o->keep + 1 > o->len) {
        o->full = 1;
        return;
    }
    memcpy(o->d + o->w, s, k);
    o->w += k;
    o->last = k ? s[k - 1] : o->last;
}

/* The closing of an escaper: written into the room kept back. */
static void kb_put_tail(kb_out *o, const char *s, size_t k)
{
    o->n += k;
    if (o->d && o->w + k + 1 <= o->len) {
        memcpy(o->d + o->w, s, k);
        o->w += k;
    }
}

static void kb_put_hex(kb_out *o, unsigned char c)
{
    char t[5];
    snprintf(t, sizeof t, "\\x%02x", c);
    kb_put(o, t, 4);
}

/* One character of display text at s: a valid, safe UTF-8 character as it is, an
 * unsafe one (or a byte that is not UTF-8) as \xNN per byte. Returns the bytes used. */
static size_t kb_put_display(kb_out *o, const char *s)
{
    const unsigned char *u = (const unsigned char *)s;
    unsigned cp = *u;
    size_t k = *u < 0x80 ? 1 : kb_utf8_seq(u, &cp);
    if (!k) {
        kb_put_hex(o, *u);
        return 1;
    }
    if (kb_unsafe_cp(cp))
        for (size_t i = 0; i < k; i++)
            kb_put_hex(o, u[i]);
    else
        kb_put(o, s, k);
    return k;
}

typedef void (*kb_core)(kb_out *o, const char *src);

/* Measure, then write: everything when it fits, else the cut with `keep` held back. */
static size_t kb_esc_run(kb_core core, size_t keep, char *dst, size_t len, const char *src)
{
    kb_out o = {0};
    if (!src)
        src = "";
    core(&o, src);
    size_t need = o.n;
    if (!dst || !len)
        return need;
    o = (kb_out){dst, len, 0, 0, need < len ? 0 : keep, 0, 0};
    core(&o, src);
    dst[o.w] = '\0';
    return need;
}

/* ---- the escapers -------------------------------------------------------------------- */

/* Display text in which no two characters that `touch` pairs may meet (C comment: "*"
 * with "/" either way, XML comment: "-" with "-"), and none of `ends` may begin or end
 * the text, where it could meet the caller's own: a space goes between or beside. */
static void kb_core_padded(kb_out *o, const char *src, int (*touch)(char prev, char c), const char *ends)
{
    char prev = '\0'; /* the last character kept as it is ('x' after anything else) */
    for (const char *p = src; *p;) {
        if ((p == src && strchr(ends, *p)) || touch(prev, *p)) {
            char unit[2] = {' ', *p};
            kb_put(o, unit, 2);
            prev = *p++;
            continue;
        }
        size_t k = kb_put_display(o, p);
        prev = k == 1 && (unsigned char)*p >= 0x20 && *p != 0x7f ? *p : 'x';
        p += k;
    }
    if (o->last && strchr(ends, o->last))
        kb_put_tail(o, " ", 1);
}

static int kb_touch_c(char prev, char c) { return (prev == '*' && c == '/') || (prev == '/' && c == '*'); }
static int kb_touch_xml(char prev, char c) { return prev == '-' && c == '-'; }
static void kb_core_c_comment(kb_out *o, const char *src) { kb_core_padded(o, src, kb_touch_c, "*/"); }
static void kb_core_xml_comment(kb_out *o, const char *src) { kb_core_padded(o, src, kb_touch_xml, "-"); }

size_t kb_esc_c_comment(char *dst, size_t len, const char *src)
{
    return kb_esc_run(kb_core_c_comment, 1, dst, len, src);
}
size_t kb_esc_xml_comment(char *dst, size_t len, const char *src)
{
    return kb_esc_run(kb_core_xml_comment, 1, dst, len, src);
}

static void kb_core_c_string(kb_out *o, const char *src)
{
    for (const unsigned char *p = (const unsigned char *)src; *p; p++) {
        char t[5];
        if (*p == '"' || *p == '\\' || *p == '?') {
            t[0] = '\\', t[1] = (char)*p;
            kb_put(o, t, 2);
        } else if (*p >= 0x20 && *p < 0x7f) {
            kb_put(o, (const char *)p, 1);
        } else {
            snprintf(t, sizeof t, "\\%03o", *p);
            kb_put(o, t, 4);
        }
    }
}

size_t kb_esc_c_string(char *dst, size_t len, const char *src)
{
    return kb_esc_run(kb_core_c_string, 0, dst, len, src);
}

/* XML text (attr 0) or attribute value (attr 1). */
static void kb_core_xml(kb_out *o, const char *src, int attr)
{
    for (const char *p = src; *p;) {
        const char *ent = NULL;
        switch (*p) {
        case '&': ent = "&amp;"; break;
        case '<': ent = "&lt;"; break;
        case '>': ent = "&gt;"; break;
        case '\r': ent = "&#13;"; break;
        case '"': ent = attr ? "&quot;" : NULL; break;
        case '\'': ent = attr ? "&apos;" : NULL; break;
        case '\t': ent = attr ? "&#9;" : "\t"; break;
        case '\n': ent = attr ? "&#10;" : "\n"; break;
        default: break;
        }
        if (ent) {
            kb_put(o, ent, strlen(ent));
            p++;
        } else
            p += kb_put_display(o, p);
    }
}

static void kb_core_xml_text(kb_out *o, const char *src) { kb_core_xml(o, src, 0); }
static void kb_core_xml_attr(kb_out *o, const char *src) { kb_core_xml(o, src, 1); }
size_t kb_esc_xml_text(char *dst, size_t len, const char *src) { return kb_esc_run(kb_core_xml_text, 0, dst, len, src); }
size_t kb_esc_xml_attr(char *dst, size_t len, const char *src)
{
    return kb_esc_run(kb_core_xml_attr, 0, dst, len, src);
}

/* RFC 4180 with OWASP's formula rule: the ' goes inside the quotes, first, so even a
 * cut field starts with it. */
static void kb_core_csv(kb_out *o, const char *src)
{
    int quote = strpbrk(src, ",\"\r\n") != NULL, opened = 0;
    if (quote) {
        kb_put(o, "\"", 1);
        opened = !o->d || o->w == 1;
    }
    if (*src && strchr("=+-@\t\r", *src))
        kb_put(o, "'", 1);
    for (const char *p = src; *p; p++)
        kb_put(o, *p == '"' ? "\"\"" : p, *p == '"' ? 2 : 1);
    if (opened)
        kb_put_tail(o, "\"", 1);
}

size_t kb_esc_csv(char *dst, size_t len, const char *src) { return kb_esc_run(kb_core_csv, 1, dst, len, src); }

static void kb_core_csv_comment(kb_out *o, const char *src)
{
    for (const char *p = src; *p;)
        if (*p == ',' || *p == '"')
            kb_put_hex(o, (unsigned char)*p++);
        else
            p += kb_put_display(o, p);
}

size_t kb_esc_csv_comment(char *dst, size_t len, const char *src)
{
    return kb_esc_run(kb_core_csv_comment, 0, dst, len, src);
}

static void kb_core_term(kb_out *o, const char *src)
{
    for (const char *p = src; *p;)
        p += kb_put_display(o, p);
}

size_t kb_esc_term(char *dst, size_t len, const char *src) { return kb_esc_run(kb_core_term, 0, dst, len, src); }

char *kb_esc_dup(kb_escaper esc, const char *src)
{
    size_t n = esc(NULL, 0, src);
    char *p = malloc(n + 1);
    if (p)
        esc(p, n + 1, src);
    return p;
}
