/* The native sampled-signal FMU: disturbances as a table of samples, the C twin of
 * cosim/export/sampled_signal.py (SampledSignal), whose docstring states the format and the
 * semantics; the variables (the output y, the Integer parameter column) are the twin's, from
 * fmu_variables.h.
 *
 * At fmi2Instantiate the table is read from <resources>/samples.csv: the header "time" and the
 * quoted names of k ≥ 1 columns, then rows of 1 + k numbers with strictly increasing times,
 * all finite (strtod reads Python's repr back to the same double). A missing or malformed file
 * fails the instantiation with a message naming the file and the line; an instance given no
 * resource location has an empty table of one column (y = 0). A column beyond k is refused at
 * fmi2ExitInitializationMode. y at a communication point t is the column's value in the last
 * row at or before t (within round-off, fmu_same_instant), 0 before the first row; the clock of
 * the communication points is t0 + n·h, counted anew after a step of another size or from
 * another time.
 */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cosim.h"
#include "fmu_variables.h"

#define SAMPLES_CSV "samples.csv"
#define MAX_LINE 4096

typedef struct {
    size_t n, k;        /* rows, value columns */
    double *t, *y;      /* the rows' times [s], (n,), and values, (n, k) row-major */
    double origin, h;   /* the clock: origin + steps·h [s] */
    double steps;
    double value;       /* y at the current communication point */
} table;

static const fmu_variable VARIABLES[] = FMU_VARIABLE_TABLE;

/* One row of 1 + k numbers "t,y1,...,yk" of line into t, y (k,): 0, or 1 if it is not. */
static int parse_row(const char *line, size_t k, double *t, double *y) {
    char *end;
    size_t j;
    *t = strtod(line, &end);
    if (end == line || !isfinite(*t)) {
        return 1;
    }
    for (j = 0; j < k; ++j) {
        if (*end != ',') {
            return 1;
        }
        line = end + 1;
        y[j] = strtod(line, &end);
        if (end == line || !isfinite(y[j])) {
            return 1;
        }
    }
    while (*end == ' ' || *end == '\r' || *end == '\n') {
        ++end;
    }
    return *end != '\0';
}

/* The number of value columns of a header line ("time","a","b": 2), or 0 if it is not one. */
static size_t header_columns(const char *line) {
    size_t k = 0;
    const char *p;
    if (strncmp(line, "\"time\"", 6) != 0) {
        return 0;
    }
    p = line + 6;
    while (*p == ',') {
        const char *close;
        if (p[1] != '"') {
            return 0;
        }
        close = strchr(p + 2, '"');
        if (close == NULL || close == p + 2) {
            return 0;
        }
        ++k;
        p = close + 1;
    }
    while (*p == ' ' || *p == '\r' || *p == '\n') {
        ++p;
    }
    return *p == '\0' ? k : 0;
}

static int read_table(table *tab, const char *folder, char *msg) {
    size_t cap = 0, len = strlen(folder);
    char *path = (char *)malloc(len + sizeof SAMPLES_CSV + 1), *line = (char *)malloc(MAX_LINE);
    double *row = NULL;
    FILE *f = NULL;
    long number = 0;
    int status = 1;
    if (path == NULL || line == NULL) {
        snprintf(msg, FMU_MSG_LEN, "out of memory");
        goto done;
    }
    memcpy(path, folder, len);
    if (len == 0 || path[len - 1] != '/') {
        path[len++] = '/';
    }
    memcpy(path + len, SAMPLES_CSV, sizeof SAMPLES_CSV);
    f = fopen(path, "r");
    if (f == NULL) {
        snprintf(msg, FMU_MSG_LEN, "%s: cannot be read (%s): the samples of the signals are this resource",
                 path, strerror(errno));
        goto done;
    }
    while (fgets(line, MAX_LINE, f) != NULL) {
        double t;
        size_t n = strlen(line), j;
        ++number;
        if (n == MAX_LINE - 1 && line[n - 1] != '\n' && !feof(f)) {
            snprintf(msg, FMU_MSG_LEN, "%s: line %ld: longer than %d characters", path, number, MAX_LINE - 2);
            goto done;
        }
        if (number == 1) {
            tab->k = header_columns(line);
            row = tab->k ? (double *)malloc(tab->k * sizeof(double)) : NULL;
            if (tab->k == 0) {
                snprintf(msg, FMU_MSG_LEN,
                         "%s: line 1: expected the header \"time\" and the quoted names of the columns", path);
                goto done;
            }
            if (row == NULL) {
                snprintf(msg, FMU_MSG_LEN, "out of memory");
                goto done;
            }
            continue;
        }
        if (strspn(line, " \r\n") == n) {
            continue; /* a blank line */
        }
        if (parse_row(line, tab->k, &t, row)) {
            snprintf(msg, FMU_MSG_LEN, "%s: line %ld: expected %lu finite numbers", path, number,
                     (unsigned long)(tab->k + 1));
            goto done;
        }
        if (tab->n > 0 && !(t > tab->t[tab->n - 1])) {
            snprintf(msg, FMU_MSG_LEN, "%s: line %ld: time %.17g does not come after %.17g", path, number, t,
                     tab->t[tab->n - 1]);
            goto done;
        }
        if (tab->n == cap) {
            size_t bigger = cap ? 2 * cap : 64;
            double *nt = (double *)realloc(tab->t, bigger * sizeof(double)), *ny;
            if (nt == NULL) {
                snprintf(msg, FMU_MSG_LEN, "out of memory");
                goto done;
            }
            tab->t = nt;
            ny = (double *)realloc(tab->y, bigger * tab->k * sizeof(double));
            if (ny == NULL) {
                snprintf(msg, FMU_MSG_LEN, "out of memory");
                goto done;
            }
            tab->y = ny;
            cap = bigger;
        }
        tab->t[tab->n] = t;
        for (j = 0; j < tab->k; ++j) {
            tab->y[tab->n * tab->k + j] = row[j];
        }
        tab->n++;
    }
    if (ferror(f)) {
        snprintf(msg, FMU_MSG_LEN, "%s: read error", path);
        goto done;
    }
    if (number == 0) {
        snprintf(msg, FMU_MSG_LEN, "%s: line 1: expected the header \"time\" and the quoted names of the columns",
                 path);
        goto done;
    }
    status = 0;
done:
    if (f != NULL) {
        fclose(f);
    }
    free(row);
    free(line);
    free(path);
    return status;
}

/* The value of column (1 … k) at t: the last row at or before t (SampleTable.at) */
static double value_at(const table *tab, double t, size_t column) {
    size_t lo = 0, hi = tab->n; /* first row with time > t: bisect_right */
    while (lo < hi) {
        size_t mid = lo + (hi - lo) / 2;
        if (t < tab->t[mid]) {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    if (lo < tab->n && fmu_same_instant(tab->t[lo], t)) {
        ++lo;
    }
    return lo ? tab->y[(lo - 1) * tab->k + column - 1] : 0.0;
}

static double now(const table *tab) { return tab->origin + tab->steps * tab->h; }

static void destroy(fmu_instance *inst) {
    table *tab = (table *)inst->model;
    if (tab != NULL) {
        free(tab->t);
        free(tab->y);
    }
    free(tab);
    inst->model = NULL;
}

static int create(fmu_instance *inst, char *msg) {
    table *tab = (table *)calloc(1, sizeof(table));
    inst->model = tab;
    if (tab == NULL) {
        snprintf(msg, FMU_MSG_LEN, "out of memory");
        return 1;
    }
    tab->k = 1; /* no resources: an empty table of one column */
    if (inst->resources != NULL && read_table(tab, inst->resources, msg) != 0) {
        destroy(inst);
        return 1;
    }
    return 0;
}

static void invalidate(fmu_instance *inst) { /* reset, setupExperiment: the clock from the start */
    table *tab = (table *)inst->model;
    tab->origin = inst->start_time;
    tab->steps = 0.0;
    tab->h = 0.0;
}

static int retune(fmu_instance *inst, const fmu_variable *var, char *msg) {
    (void)inst; (void)var; (void)msg; /* no parameters */
    return 0;
}

static int prepare(fmu_instance *inst, char *msg) {
    const table *tab = (const table *)inst->model;
    double column = inst->value[FMU_VR_column];
    if (column > (double)tab->k) {
        snprintf(msg, FMU_MSG_LEN, "column = %.0f, but resources/" SAMPLES_CSV " has %lu value column(s)", column,
                 (unsigned long)tab->k);
        return 1;
    }
    return 0;
}

static int refresh(fmu_instance *inst, char *msg) {
    table *tab = (table *)inst->model;
    size_t column = (size_t)inst->value[FMU_VR_column];
    (void)msg;
    if (column >= 1 && column <= tab->k) {
        tab->value = value_at(tab, now(tab), column);
    }
    return 0;
}

static double output(fmu_instance *inst, const fmu_variable *var) {
    (void)var; /* y is the only output */
    return ((table *)inst->model)->value;
}

static int advance(fmu_instance *inst, double t, double h, char *msg) {
    table *tab = (table *)inst->model;
    (void)msg;
    if (!(fmu_same_instant(h, tab->h) && fmu_same_instant(t, now(tab)))) {
        tab->origin = t;
        tab->steps = 0.0;
        tab->h = h;
    }
    tab->steps += 1.0;
    return FMU_STEP_DONE;
}

static size_t state_size(const fmu_instance *inst) {
    (void)inst;
    return 4;
}

static void save(const fmu_instance *inst, double *state) {
    const table *tab = (const table *)inst->model;
    state[0] = 1.0;
    state[1] = tab->origin;
    state[2] = tab->steps;
    state[3] = tab->h;
}

static int restore(fmu_instance *inst, const double *state, size_t n, char *msg) {
    table *tab = (table *)inst->model;
    if (n != 4 || state[0] != 1.0 || !isfinite(state[1]) || !isfinite(state[3]) || !(state[2] >= 0.0) ||
        state[2] != floor(state[2])) {
        snprintf(msg, FMU_MSG_LEN, "not a state of this signal's clock");
        return 1;
    }
    tab->origin = state[1];
    tab->steps = state[2];
    tab->h = state[3];
    return 0;
}

const fmu_class fmu_model_class = {
    FMU_MODEL_IDENTIFIER, FMU_GUID, VARIABLES, sizeof VARIABLES / sizeof VARIABLES[0],
    create, destroy, NULL, invalidate, retune, prepare, refresh, output, advance, state_size, save, restore,
};
