/* test_names — names are data, never code (kb_names.h; issue 20, item 7).
 *
 * One table per rule, one row per case, one loop each:
 *  - every escaper with every attack of the issue: "*" "/" closing a C comment around
 *    an injected constructor, quotes, backslashes and trigraphs in a C string, "-->" and
 *    "--" in an XML comment, quotes and markup in an XML attribute, formula cells,
 *    commas, quotes and line breaks in CSV, ESC [2J, OSC titles, CR, BEL, C1 and bidi
 *    controls on a terminal; each row gives the exact expected output;
 *  - every escaper cut at every buffer length: the snprintf contract, and the cut text
 *    still passes the escaper's safety check (no half entity, no lone backslash);
 *  - kb_name_check: the identifiers kneebench uses are accepted, the attacks refused,
 *    and the message names the offending character and its position without carrying
 *    the raw byte. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kb_error.h"
#include "kb_names.h"
#include "kb_test.h"

/* ---- what "safe" means for each output language, checked on every output ---------- */

static int has_ctl(const char *s, const char *allowed)
{
    for (const unsigned char *p = (const unsigned char *)s; *p; p++)
        if ((*p < 0x20 || *p == 0x7f) && !strchr(allowed, *p))
            return 1;
    return 0;
}

/* A C block comment's text: nothing that opens or closes a comment, in it or at its
 * ends, no control byte. */
static int safe_c_comment(const char *s, const char *src)
{
    size_t n = strlen(s);
    (void)src;
    return !strstr(s, "*/") && !strstr(s, "/*") && !has_ctl(s, "") &&
           !(n && (s[0] == '*' || s[0] == '/' || s[n - 1] == '*' || s[n - 1] == '/'));
}

/* A C string literal's inside: decodes (\" \\ \? and three-digit octal only, no raw
 * quote, pure printable ASCII) to a prefix of src. */
static int safe_c_string(const char *s, const char *src)
{
    char val[4096];
    size_t k = 0;
    for (const char *p = s; *p; p++) {
        if ((unsigned char)*p < 0x20 || (unsigned char)*p >= 0x7f || *p == '"')
            return 0;
        if (*p != '\\') {
            val[k++] = *p;
            continue;
        }
        p++;
        if (*p == '"' || *p == '\\' || *p == '?')
            val[k++] = *p;
        else if (p[0] >= '0' && p[0] <= '7' && p[1] >= '0' && p[1] <= '7' && p[2] >= '0' && p[2] <= '7') {
            val[k++] = (char)((p[0] - '0') * 64 + (p[1] - '0') * 8 + (p[2] - '0'));
            p += 2;
        } else
            return 0;
    }
    return !strncmp(val, src, k);
}

/* Every '&' starts one of the references the escapers write. */
static int refs_ok(const char *s)
{
    static const char *const refs[] = {"&amp;", "&lt;", "&gt;", "&quot;", "&apos;", "&#9;", "&#10;", "&#13;"};
    for (const char *p = strchr(s, '&'); p; p = strchr(p + 1, '&')) {
        size_t i;
        for (i = 0; i < sizeof refs / sizeof refs[0]; i++)
            if (!strncmp(p, refs[i], strlen(refs[i])))
                break;
        if (i == sizeof refs / sizeof refs[0])
            return 0;
    }
    return 1;
}

static int safe_xml_text(const char *s, const char *src)
{
    (void)src;
    return !strchr(s, '<') && !strchr(s, '>') && refs_ok(s) && !has_ctl(s, "\t\n");
}

static int safe_xml_attr(const char *s, const char *src)
{
    return safe_xml_text(s, src) && !strchr(s, '"') && !strchr(s, '\'') && !has_ctl(s, "");
}

static int safe_xml_comment(const char *s, const char *src)
{
    size_t n = strlen(s);
    (void)src;
    return !strstr(s, "--") && !(n && (s[0] == '-' || s[n - 1] == '-')) && !has_ctl(s, "\t\n");
}

/* One RFC 4180 field whose value a spreadsheet cannot take for a formula. */
static int safe_csv(const char *s, const char *src)
{
    (void)src;
    if (*s == '"') {
        size_t n = strlen(s);
        if (n < 2 || s[n - 1] != '"')
            return 0;
        for (size_t i = 1; i + 1 < n; i++)
            if (s[i] == '"' && s[++i] != '"')
                return 0; /* a lone quote inside ends the field early */
        s++;
    } else if (strpbrk(s, ",\"\r\n"))
        return 0;
    return !strchr("=+-@\t\r", *s) || !*s;
}

static int safe_csv_comment(const char *s, const char *src)
{
    (void)src;
    return !strpbrk(s, ",\"") && !has_ctl(s, "");
}

/* No control byte, C1 control or bidi override reaches the terminal. */
static int safe_term(const char *s, const char *src)
{
    (void)src;
    return !has_ctl(s, "") && !strstr(s, "\xc2\x9b") && !strstr(s, "\xe2\x80\xae") && !strchr(s, '\x9b');
}

typedef struct lang {
    const char *name;
    kb_escaper esc;
    int (*safe)(const char *out, const char *src);
    int cut_keeps_prefix; /* a cut output is a prefix of the whole (no closing added) */
} lang;

static const lang L_CCOM = {"c-comment", kb_esc_c_comment, safe_c_comment, 0};
static const lang L_CSTR = {"c-string", kb_esc_c_string, safe_c_string, 1};
static const lang L_XTXT = {"xml-text", kb_esc_xml_text, safe_xml_text, 1};
static const lang L_XATT = {"xml-attr", kb_esc_xml_attr, safe_xml_attr, 1};
static const lang L_XCOM = {"xml-comment", kb_esc_xml_comment, safe_xml_comment, 0};
static const lang L_CSV = {"csv", kb_esc_csv, safe_csv, 0};
static const lang L_CSVC = {"csv-comment", kb_esc_csv_comment, safe_csv_comment, 1};
static const lang L_TERM = {"terminal", kb_esc_term, safe_term, 1};

/* legend: output language, attack (or ordinary text), exact expected output */
static const struct {
    const lang *l;
    const char *in, *want;
} rows[] = {
    /* C comment: a name that closes the comment and compiles a constructor */
    {&L_CCOM, "F090E000_normal", "F090E000_normal"},
    {&L_CCOM, "x */ __attribute__((constructor)) static void pwn(void) { system(\"id\"); } /* y",
     "x * / __attribute__((constructor)) static void pwn(void) { system(\"id\"); } / * y"},
    {&L_CCOM, "*/", " * / "},
    {&L_CCOM, "a/*b", "a/ *b"},
    {&L_CCOM, "end*", "end* "},
    {&L_CCOM, "/start", " /start"},
    {&L_CCOM, "line1\n#include <evil.h>", "line1\\x0a#include <evil.h>"},
    {&L_CCOM, "a\x1b[2Jb", "a\\x1b[2Jb"},
    {&L_CCOM,
     "a\xe2\x80\xae"
     "b",
     "a\\xe2\\x80\\xaeb"},
    {&L_CCOM, "M\xc3\xbcller", "M\xc3\xbcller"},
    /* C string literal: the value byte for byte, nothing that ends the literal */
    {&L_CSTR, "knee", "knee"},
    {&L_CSTR, "say \"hi\"", "say \\\"hi\\\""},
    {&L_CSTR, "\"); system(\"id\"); (\"", "\\\"); system(\\\"id\\\"); (\\\""},
    {&L_CSTR, "back\\slash", "back\\\\slash"},
    {&L_CSTR, "a\nb", "a\\012b"},
    {&L_CSTR, "?\?/", "\\?\\?/"}, /* "??/": a trigraph for a backslash */
    {&L_CSTR, "\x1b[2J", "\\033[2J"},
    {&L_CSTR,
     "\x01"
     "7",
     "\\0017"},
    {&L_CSTR, "\xc3\xa9", "\\303\\251"},
    /* XML character data */
    {&L_XTXT, "knee_angle_r", "knee_angle_r"},
    {&L_XTXT, "<b>&amp;</b>", "&lt;b&gt;&amp;amp;&lt;/b&gt;"},
    {&L_XTXT, "]]>", "]]&gt;"},
    {&L_XTXT, "a\rb", "a&#13;b"},
    {&L_XTXT, "a\tb\nc", "a\tb\nc"},
    {&L_XTXT, "a\x1b[2Jb", "a\\x1b[2Jb"},
    {&L_XTXT, "\xff", "\\xff"},
    /* XML attribute: an attribute added to the actuator */
    {&L_XATT, "knee", "knee"},
    {&L_XATT, "knee\" gear=\"999", "knee&quot; gear=&quot;999"},
    {&L_XATT, "knee' gear='999", "knee&apos; gear=&apos;999"},
    {&L_XATT, "a<b&c>", "a&lt;b&amp;c&gt;"},
    {&L_XATT, "a\nb\tc\rd", "a&#10;b&#9;c&#13;d"},
    {&L_XATT, "\x01", "\\x01"},
    /* XML comment: a comment closed and an element added */
    {&L_XCOM, "campaign.h5", "campaign.h5"},
    {&L_XCOM, "x --> <general name=\"evil\"/> <!-- y", "x - -> <general name=\"evil\"/> <!- - y"},
    {&L_XCOM, "---", " - - - "},
    {&L_XCOM, "a-", "a- "},
    {&L_XCOM, "-a", " -a"},
    {&L_XCOM, "O-ring_5bar_a", "O-ring_5bar_a"},
    {&L_XCOM, "\x1b]0;title\x07", "\\x1b]0;title\\x07"},
    /* CSV field: formulas, separators, quotes, line breaks */
    {&L_CSV, "F090E000_normal", "F090E000_normal"},
    {&L_CSV, "=HYPERLINK(\"http://evil/?\"&A1,\"click\")", "\"'=HYPERLINK(\"\"http://evil/?\"\"&A1,\"\"click\"\")\""},
    {&L_CSV, "=1+1", "'=1+1"},
    {&L_CSV, "+1+1", "'+1+1"},
    {&L_CSV, "-2+3", "'-2+3"},
    {&L_CSV, "@SUM(A1:A2)", "'@SUM(A1:A2)"},
    {&L_CSV, "\t=1", "'\t=1"},
    {&L_CSV, "\r=1", "\"'\r=1\""},
    {&L_CSV, "a,b", "\"a,b\""},
    {&L_CSV, "say \"hi\"", "\"say \"\"hi\"\"\""},
    {&L_CSV, "two\nlines", "\"two\nlines\""},
    {&L_CSV, "=1,2", "\"'=1,2\""},
    {&L_CSV, "", ""},
    /* CSV comment line: stays one cell */
    {&L_CSVC, "campaign.h5", "campaign.h5"},
    {&L_CSVC, "x,=HYPERLINK(\"e\")", "x\\x2c=HYPERLINK(\\x22e\\x22)"},
    {&L_CSVC, "a\nb,c", "a\\x0ab\\x2cc"},
    {&L_CSVC, "a\r", "a\\x0d"},
    /* terminal: escape sequences, overwritten lines, bells, 8-bit and Unicode controls */
    {&L_TERM, "F090E000_normal", "F090E000_normal"},
    {&L_TERM, "\x1b[2J", "\\x1b[2J"},
    {&L_TERM, "\x1b]0;pwned\x07", "\\x1b]0;pwned\\x07"},
    {&L_TERM, "ok\rFAKE ok", "ok\\x0dFAKE ok"},
    {&L_TERM, "bell\x07", "bell\\x07"},
    {&L_TERM,
     "\xc2\x9b"
     "2J",
     "\\xc2\\x9b2J"},
    {&L_TERM,
     "\x9b"
     "2J",
     "\\x9b2J"},
    {&L_TERM,
     "M\xc3\xbcller \xc2\xb1"
     "0.5 \xc2\xb0"
     "C",
     "M\xc3\xbcller \xc2\xb1"
     "0.5 \xc2\xb0"
     "C"},
    {&L_TERM,
     "a\xe2\x80\xae"
     "b",
     "a\\xe2\\x80\\xaeb"},
    {&L_TERM, "\xc0\xaf", "\\xc0\\xaf"},
    {&L_TERM, "\xed\xa0\x80", "\\xed\\xa0\\x80"},
    {&L_TERM, "\xe2\x80", "\\xe2\\x80"},
    {&L_TERM, "a\nb", "a\\x0ab"},
    {&L_TERM, "\x7f", "\\x7f"},
    {&L_TERM, "C:\\dir", "C:\\dir"},
};

/* The bytes of s with the unprintable ones in \xNN, for the failure messages. */
static const char *show(const char *s, char *buf, size_t len)
{
    size_t k = 0;
    for (const unsigned char *p = (const unsigned char *)s; *p && k + 5 < len; p++)
        k += (size_t)snprintf(buf + k, len - k, *p >= 0x20 && *p < 0x7f ? "%c" : "\\x%02x", *p);
    buf[k] = '\0';
    return buf;
}

static void test_escapers(void)
{
    for (size_t i = 0; i < sizeof rows / sizeof rows[0]; i++) {
        const lang *l = rows[i].l;
        char out[4096], a[512], b[512];
        size_t need = l->esc(out, sizeof out, rows[i].in);
        KB_CHECK(!strcmp(out, rows[i].want), "row %zu (%s) '%s': got '%s', want '%s'", i, l->name,
                 show(rows[i].in, a, sizeof a), show(out, b, sizeof b), show(rows[i].want, a + 256, 256));
        KB_CHECK(need == strlen(rows[i].want), "row %zu (%s): returns %zu, want %zu", i, l->name, need,
                 strlen(rows[i].want));
        KB_CHECK(l->safe(out, rows[i].in), "row %zu (%s): output '%s' is not safe", i, l->name, show(out, a, sizeof a));
        char *dup = kb_esc_dup(l->esc, rows[i].in);
        KB_CHECK(dup && !strcmp(dup, out), "row %zu (%s): kb_esc_dup differs", i, l->name);
        free(dup);
    }
}

/* Every row cut at every length: the same return value, a NUL within the buffer, and a
 * cut text that is still safe (and, where nothing closes it, a prefix of the whole). */
static void test_cuts(void)
{
    for (size_t i = 0; i < sizeof rows / sizeof rows[0]; i++) {
        const lang *l = rows[i].l;
        size_t need = strlen(rows[i].want);
        int bad = 0;
        for (size_t len = 0; len <= need + 1 && !bad; len++) {
            char buf[4096], a[512];
            memset(buf, 'Z', sizeof buf);
            size_t r = l->esc(len ? buf : NULL, len, rows[i].in);
            bad = r != need || (len && (memchr(buf, '\0', len) == NULL));
            if (!bad && len) {
                bad = !l->safe(buf, rows[i].in) || (len > need && strcmp(buf, rows[i].want)) ||
                      (l->cut_keeps_prefix && strncmp(buf, rows[i].want, strlen(buf)));
            }
            KB_CHECK(!bad, "row %zu (%s) cut to %zu bytes: returns %zu (want %zu), '%s'", i, l->name, len, r, need,
                     len ? show(buf, a, sizeof a) : "");
            if (len == 0)
                KB_CHECK(buf[0] == 'Z', "row %zu (%s): wrote into a buffer of length 0", i, l->name);
        }
    }
}

static void test_names(void)
{
    char long63[64], long64[65], long16[17];
    memset(long63, 'a', 63), long63[63] = '\0';
    memset(long64, 'a', 64), long64[64] = '\0';
    memset(long16, 'n', 16), long16[16] = '\0';
    /* legend: kind, name, expected status, a piece the message must hold (refusals) */
    const struct {
        kb_name_kind kind;
        const char *name;
        int rc;
        const char *says;
    } names[] = {
        {KB_NAME_RUN, "O-ring_5bar_a", KB_OK, NULL},
        {KB_NAME_RUN, "F090E000_normal", KB_OK, NULL},
        {KB_NAME_RUN, "v0_e10_1", KB_OK, NULL},
        {KB_NAME_RUN, "emps.train-2", KB_OK, NULL},
        {KB_NAME_RUN, long63, KB_OK, NULL},
        {KB_NAME_RUN, "-x", KB_EFORMAT, "'-' at position 1"},
        {KB_NAME_RUN, "=x", KB_EFORMAT, "'=' at position 1"},
        {KB_NAME_RUN, "+x", KB_EFORMAT, "'+' at position 1"},
        {KB_NAME_RUN, "@x", KB_EFORMAT, "'@' at position 1"},
        {KB_NAME_RUN, ".hidden", KB_EFORMAT, "'.' at position 1"},
        {KB_NAME_RUN, "a,b", KB_EFORMAT, "',' at position 2"},
        {KB_NAME_RUN, "a b", KB_EFORMAT, "' ' at position 2"},
        {KB_NAME_RUN, "a/b", KB_EFORMAT, "'/' at position 2"},
        {KB_NAME_RUN, "ab*/c", KB_EFORMAT, "'*' at position 3"},
        {KB_NAME_RUN, "x\"y", KB_EFORMAT, "'\"' at position 2"},
        {KB_NAME_RUN, "run\x1b[2J", KB_EFORMAT, "'\\x1b' at position 4"},
        {KB_NAME_RUN, "M\xc3\xbcller", KB_EFORMAT, "U+00FC at position 2"},
        {KB_NAME_RUN, "a\xff", KB_EFORMAT, "'\\xff' at position 2"},
        {KB_NAME_RUN, "", KB_EFORMAT, "empty"},
        {KB_NAME_RUN, NULL, KB_EFORMAT, "empty"},
        {KB_NAME_RUN, long64, KB_EFORMAT, "longer than the 63"},
        {KB_NAME_CADENCE, "normal", KB_OK, NULL},
        {KB_NAME_CADENCE, "pulses", KB_OK, NULL},
        {KB_NAME_CADENCE, long16, KB_EFORMAT, "cadence"},
        {KB_NAME_CADENCE, "a\nb", KB_EFORMAT, "'\\x0a' at position 2"},
        {KB_NAME_STATUS, "complete", KB_OK, NULL},
        {KB_NAME_GROUP, "alt_4phase", KB_OK, NULL},
        {KB_NAME_COORDINATE, "knee_angle_r", KB_OK, NULL},
        {KB_NAME_COORDINATE, "knee\" x=\"1", KB_EFORMAT, "'\"' at position 5"},
        {KB_NAME_JOINT, "knee", KB_OK, NULL},
        {KB_NAME_JOINT, "knee--><x/>", KB_EFORMAT, "'>' at position 7"},
    };
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++) {
        char a[512];
        int rc = kb_name_check(names[i].kind, names[i].name);
        const char *msg = kb_strerror(rc);
        KB_CHECK(rc == names[i].rc, "name %zu '%s': status %d, want %d (%s)", i,
                 names[i].name ? show(names[i].name, a, sizeof a) : "(null)", rc, names[i].rc, msg);
        if (names[i].says && rc)
            KB_CHECK(strstr(msg, names[i].says) && strstr(msg, kb_name_kind_text(names[i].kind)) && safe_term(msg, ""),
                     "name %zu: message '%s' should say \"%s\", name the kind, hold no control byte", i,
                     show(msg, a, sizeof a), names[i].says);
    }
    /* lists of run ids (fit_runs, provenance) */
    const struct {
        const char *list;
        int rc;
        const char *says;
    } lists[] = {
        {"F000E000_normal,F000E000_slow", KB_OK, NULL},
        {"", KB_OK, NULL},
        {"a,,b", KB_EFORMAT, "empty"},
        {"a,b c", KB_EFORMAT, "' ' at position 2"},
        {"x */ __attribute__((constructor)) void f(void){} /*", KB_EFORMAT, "' ' at position 2"},
    };
    for (size_t i = 0; i < sizeof lists / sizeof lists[0]; i++) {
        int rc = kb_name_check_list(KB_NAME_RUN, lists[i].list);
        KB_CHECK(rc == lists[i].rc, "list %zu '%s': status %d, want %d (%s)", i, lists[i].list, rc, lists[i].rc,
                 kb_strerror(rc));
        if (lists[i].says && rc)
            KB_CHECK(strstr(kb_strerror(rc), lists[i].says), "list %zu: message '%s' should say \"%s\"", i,
                     kb_strerror(rc), lists[i].says);
    }
}

int main(void)
{
    test_escapers();
    test_cuts();
    test_names();
    return kb_test_done("test_names");
}
