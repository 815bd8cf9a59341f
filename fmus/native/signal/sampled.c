/* The native sampled-signal FMU: disturbances as a table of samples, the C twin of
 * cosim/export/sampled_signal.py (SampledSignal), whose docstring states the format, its
 * grammar and the semantics; the variables (the output y, the Integer parameter column) are the
 * twin's, from fmu_variables.h.
 *
 * At fmi2Instantiate the table is read from <resources>/samples.csv by the twin's grammar: the
 * header "time" and the quoted names of k ≥ 1 columns, then rows of 1 + k decimal numbers with
 * strictly increasing times, all finite. A number is read by strtod with the '.' turned into the
 * locale's decimal point, so that a host that set another LC_NUMERIC reads Python's repr back to
 * the same double. A missing or malformed file fails the instantiation with the twin's message
 * naming the file and the line; a resource location that is not a file URI fails it too; an
 * instance given no resource location has an empty table of one column (y = 0). A column beyond
 * k is refused at fmi2ExitInitializationMode. y at a communication point t is the column's value
 * in the last row at or before t (within round-off, fmu_same_instant), 0 before the first row;
 * the clock of the communication points is t0 + n·h, counted anew after a step of another size
 * or from another time.
 */
#include <errno.h>
#include <locale.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cosim.h"
#include "fmu_variables.h"

#define SAMPLES_CSV "samples.csv"
#define MAX_NUMBER 64  /* characters of a number (the twin's MAX_NUMBER) */

typedef struct {
    size_t n, k;        /* rows, value columns */
    double *t, *y;      /* the rows' times [s], (n,), and values, (n, k) row-major */
    double origin, h;   /* the clock: origin + steps·h [s] */
    double steps;
    double value;       /* y at the current communication point */
} table;

static const fmu_variable VARIABLES[] = FMU_VARIABLE_TABLE;

static int is_digit(char c) { return c >= '0' && c <= '9'; }

/* A number of the grammar, [+-]?(d+(.d*)?|.d+)([eE][+-]?d+)?, at s (before end): its length, or
 * 0 if there is none there or it is longer than MAX_NUMBER. */
static size_t number_length(const char *s, const char *end) {
    const char *p = s;
    size_t digits = 0;
    if (p < end && (*p == '+' || *p == '-')) ++p;
    while (p < end && is_digit(*p)) ++p, ++digits;
    if (p < end && *p == '.') {
        ++p;
        while (p < end && is_digit(*p)) ++p, ++digits;
    }
    if (digits == 0) return 0;
    if (p < end && (*p == 'e' || *p == 'E')) {
        const char *q = p + 1;
        if (q < end && (*q == '+' || *q == '-')) ++q;
        if (!(q < end && is_digit(*q))) return 0;
        while (q < end && is_digit(*q)) ++q;
        p = q;
    }
    return (size_t)(p - s) <= MAX_NUMBER ? (size_t)(p - s) : 0;
}

/* The double of a number of length n at s (number_length), read in any locale */
static double read_number(const char *s, size_t n) {
    char buf[MAX_NUMBER + 1];
    const char *point = localeconv()->decimal_point;
    size_t i;
    for (i = 0; i < n; ++i) buf[i] = (s[i] == '.' && point != NULL && point[0] != '\0') ? point[0] : s[i];
    buf[n] = '\0';
    return strtod(buf, NULL);
}

/* One row of 1 + k numbers separated by commas, exactly filling [s, end): into t and y (k,).
 * 0; 1 if it is not such a row; 2 if a number is not finite. */
static int parse_row(const char *s, const char *end, size_t k, double *t, double *y) {
    size_t j, n;
    int infinite = 0;
    for (j = 0; j <= k; ++j) {
        double v;
        if (j > 0) {
            if (s >= end || *s != ',') return 1;
            ++s;
        }
        n = number_length(s, end);
        if (n == 0) return 1;
        v = read_number(s, n);
        infinite |= !isfinite(v);
        if (j == 0) *t = v;
        else y[j - 1] = v;
        s += n;
    }
    return s != end ? 1 : (infinite ? 2 : 0);
}

/* The number of value columns of the header [s, end) ("time","a","b": 2), or 0 if it is not one:
 * names of printable ASCII but '"' and ','. */
static size_t header_columns(const char *s, const char *end) {
    size_t k = 0;
    if ((size_t)(end - s) < 6 || strncmp(s, "\"time\"", 6) != 0) return 0;
    s += 6;
    while (s < end) {
        const char *p;
        if (*s != ',' || s + 1 >= end || s[1] != '"') return 0;
        for (p = s + 2; p < end && *p != '"'; ++p)
            if (*p < 0x20 || *p > 0x7e || *p == ',') return 0;
        if (p >= end || p == s + 2) return 0;
        ++k;
        s = p + 1;
    }
    return k;
}

static int add_row(table *tab, size_t *cap, double t, const double *row) {
    size_t j;
    if (tab->n == *cap) {
        size_t bigger = *cap ? 2 * *cap : 64;
        double *nt, *ny;
        if (*cap > SIZE_MAX / 2 || bigger > SIZE_MAX / sizeof(double) / tab->k) return 1;
        nt = (double *)realloc(tab->t, bigger * sizeof(double));
        if (nt == NULL) return 1;
        tab->t = nt;
        ny = (double *)realloc(tab->y, bigger * tab->k * sizeof(double));
        if (ny == NULL) return 1;
        tab->y = ny;
        *cap = bigger;
    }
    tab->t[tab->n] = t;
    for (j = 0; j < tab->k; ++j) tab->y[tab->n * tab->k + j] = row[j];
    tab->n++;
    return 0;
}

static int read_table(table *tab, const fmu_instance *inst, char *msg) {
    size_t cap = 0, size = 0, i;
    char *path = NULL, *text = NULL;
    const char *line, *stop;
    double *row = NULL;
    long number = 0;
    int status = 1, got = fmu_read_resource(inst, SAMPLES_CSV, (size_t)-1 / 2, &text, &size, &path, msg);
    if (got == FMU_RESOURCE_ABSENT && path != NULL) {
        snprintf(msg, FMU_MSG_LEN, "%s: cannot be read (%s): the samples of the signals are this resource", path,
                 strerror(ENOENT));
    } else if (got != FMU_RESOURCE_READ) {
        size_t n = strlen(msg);
        snprintf(msg + n, FMU_MSG_LEN - n, ": the samples of the signals are this resource");
    }
    if (got != FMU_RESOURCE_READ) {
        goto done;
    }
    for (i = 0; i < size; ++i) { /* ASCII only; the line of the first other byte */
        if ((unsigned char)text[i] > 0x7f || text[i] == '\0') {
            long at = 1;
            size_t j;
            for (j = 0; j < i; ++j) at += text[j] == '\n';
            snprintf(msg, FMU_MSG_LEN, "%s: line %ld: not ASCII", path, at);
            goto done;
        }
    }
    for (line = text;; line = stop + 1) { /* every line, the last one too (perhaps empty) */
        const char *end;
        double t = 0.0; /* set by parse_row; initialised for -O3's -Wmaybe-uninitialized */
        int bad;
        stop = memchr(line, '\n', (size_t)(text + size - line));
        if (stop == NULL) stop = text + size;
        end = (stop > line && stop[-1] == '\r') ? stop - 1 : stop;
        ++number;
        if (number == 1) {
            tab->k = header_columns(line, end);
            if (tab->k == 0) {
                snprintf(msg, FMU_MSG_LEN, "%s: line 1: expected the header \"time\",\"<name>\",... "
                         "(names of printable ASCII but quotes and commas)", path);
                goto done;
            }
            row = (double *)malloc(tab->k * sizeof(double));
            if (row == NULL) {
                snprintf(msg, FMU_MSG_LEN, "out of memory");
                goto done;
            }
        } else if (end != line) { /* a row; a blank line is skipped */
            bad = parse_row(line, end, tab->k, &t, row);
            if (bad) {
                if (bad == 1)
                    snprintf(msg, FMU_MSG_LEN, "%s: line %ld: expected %lu numbers separated by commas", path,
                             number, (unsigned long)(tab->k + 1));
                else
                    snprintf(msg, FMU_MSG_LEN, "%s: line %ld: a number is not finite", path, number);
                goto done;
            }
            if (tab->n > 0 && !(t > tab->t[tab->n - 1])) {
                snprintf(msg, FMU_MSG_LEN, "%s: line %ld: time %.17g does not come after %.17g", path, number, t,
                         tab->t[tab->n - 1]);
                goto done;
            }
            if (add_row(tab, &cap, t, row)) {
                snprintf(msg, FMU_MSG_LEN, "out of memory");
                goto done;
            }
        }
        if (stop >= text + size) break;
    }
    status = 0;
done:
    free(text);
    free(row);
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
    tab->k = 1; /* no resource location: an empty table of one column */
    if (inst->resources == NULL && inst->resource_location != NULL) {
        snprintf(msg, FMU_MSG_LEN, "the resource location %.200s is not a file URI of a local folder: "
                 "the samples of the signals are its samples.csv", inst->resource_location);
        destroy(inst);
        return 1;
    }
    if (inst->resources != NULL && read_table(tab, inst, msg) != 0) {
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
