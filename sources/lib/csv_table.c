#include "lib/csv_table.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static bool blank_or_comment(const char *p)
{
    while (*p == ' ' || *p == '\t') p++;
    return *p == '#' || *p == '\0' || *p == '\n' || *p == '\r';
}

static bool read_field(const char **p, double *value)
{
    static const struct {
        const char *word;
        double value;
    } words[] = {{"up", 1.0}, {"down", 0.0}, {"true", 1.0}, {"false", 0.0}};
    while (**p == ' ') (*p)++;
    for (size_t k = 0; k < sizeof words / sizeof words[0]; k++) {
        size_t n = strlen(words[k].word);
        if (strncmp(*p, words[k].word, n) == 0 && strchr(", \r\n", (*p)[n] ? (*p)[n] : '\n')) {
            *value = words[k].value;
            *p += n;
            return true;
        }
    }
    char *end;
    errno = 0;
    *value = strtod(*p, &end);
    /* an overflow is no number; an underflow (5e-324) is the tiny number it reads as */
    if (end == *p || (errno == ERANGE && fabs(*value) > 1.0) || !isfinite(*value)) return false;
    *p = end;
    return true;
}

bool csv_read(const char *path, const char *header, CsvTable *table, char *error, int error_size)
{
    FILE *file = fopen(path, "r");
    if (!file) {
        snprintf(error, (size_t)error_size, "%s cannot be opened: %s.", path, strerror(errno));
        return false;
    }
    table->n_rows = 0;
    table->n_cols = 1;
    for (const char *c = header; *c; c++) table->n_cols += *c == ',';
    char line[512];
    int line_no = 0;
    bool have_header = false, ok = true;
    while (ok && fgets(line, sizeof line, file)) {
        line_no++;
        if (blank_or_comment(line)) continue;
        if (!have_header) {
            const char *p = line;
            while (*p == ' ') p++;
            size_t n = strlen(header);
            if (strncmp(p, header, n) != 0 || !strchr(" \r\n", p[n] ? p[n] : '\n')) {
                snprintf(error, (size_t)error_size, "%s:%d: expected the header '%s'.", path, line_no, header);
                ok = false;
            }
            have_header = true;
            continue;
        }
        if (table->n_rows >= CSV_MAX_ROWS || table->n_cols > CSV_MAX_COLS) {
            snprintf(error, (size_t)error_size, "%s:%d: more than %d rows or %d columns.", path, line_no,
                     CSV_MAX_ROWS, CSV_MAX_COLS);
            ok = false;
            break;
        }
        const char *p = line;
        int r = table->n_rows;
        for (int c = 0; ok && c < table->n_cols; c++) {
            if (!read_field(&p, &table->value[r][c])) ok = false;
            while (*p == ' ') p++;
            if (ok && c < table->n_cols - 1) {
                if (*p == ',') p++;
                else ok = false;
            }
        }
        while (ok && (*p == ' ' || *p == '\r' || *p == '\n')) p++;
        if (ok && *p != '\0') ok = false;
        if (!ok) {
            int shown = (int)strcspn(line, "\r\n"); /* the row without its line end: the message is one line */
            if (shown > 60) shown = 60;
            snprintf(error, (size_t)error_size, "%s:%d: not a row of %d finite numbers for '%s': %.*s", path,
                     line_no, table->n_cols, header, shown, line);
            break;
        }
        table->line[r] = line_no;
        table->n_rows++;
    }
    if (ok && !have_header) {
        snprintf(error, (size_t)error_size, "%s: no header line '%s'.", path, header);
        ok = false;
    }
    fclose(file);
    return ok;
}
