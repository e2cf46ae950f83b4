/* A small numeric CSV reader shared by the C FMUs' resource tables: '#' comment lines, one header
 * line that must match, then rows of numbers. The words up/down and true/false read as 1/0. */
#ifndef LIB_CSV_TABLE_H
#define LIB_CSV_TABLE_H

#include <stdbool.h>

#include "fmi/fmu_defs.h"

#define CSV_MAX_ROWS 512
#define CSV_MAX_COLS 8

typedef struct {
    int n_rows, n_cols;
    int line[CSV_MAX_ROWS]; /* file line of each row, for messages */
    double value[CSV_MAX_ROWS][CSV_MAX_COLS];
} CsvTable;

/* Reads path; the header must equal `header` (its columns set n_cols). On failure writes a
 * message naming the file and line into error and returns false. */
FMU_INTERNAL bool csv_read(const char *path, const char *header, CsvTable *table, char *error, int error_size);

#endif
