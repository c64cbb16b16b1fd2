/* Times one filter step through a built FMU's FMI 2.0 interface: set the inputs, read the
 * outputs (this runs the observer update and the QP), doStep. Driven by benchmarks/fmu_step.py.
 *
 *   fmu_step_bench BINARY.so GUID INPUTS.csv STEP_SIZE PASSES IN_VRS OUT_VRS [INT_PARAMS
 *                  [REAL_PARAMS [INPUTS2.csv]]]
 *
 * INPUTS.csv: one row per step, the input values in the order of IN_VRS (comma-separated value
 * references, like OUT_VRS). INT_PARAMS: "vr=value,..." set with fmi2SetInteger before
 * initialization (e.g. the configuration enumeration). Each pass replays the trace from a fresh
 * initialization.
 * Prints: "steps <n> median_ns <..> p99_ns <..> mean_ns <..> min_ns <..>".
 * REAL_PARAMS ("vr=value,...", fmi2SetReal): a second instance with them set as well is stepped
 * on the same rows, interleaved step by step with the first in this process, and a second line
 * "variant steps <n> ..." gives its times (e.g. the latency-aware step against today's).
 * INPUTS2.csv: the variant's own rows (as many as INPUTS.csv), e.g. its own closed loop.
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"

#define MAX_VRS 64

static void quiet_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                         fmi2String category, fmi2String message, ...) {
    (void)env;
    (void)name;
    (void)category;
    if (status >= fmi2Error) {
        va_list args;
        va_start(args, message);
        fprintf(stderr, "FMU error: ");
        vfprintf(stderr, message, args);
        fprintf(stderr, "\n");
        va_end(args);
    }
}

static int parse_vrs(const char *text, fmi2ValueReference *vrs) {
    int n = 0;
    const char *p = text;
    while (*p && n < MAX_VRS) {
        char *end;
        unsigned long v = strtoul(p, &end, 10);
        if (end == p) {
            return -1;
        }
        vrs[n++] = (fmi2ValueReference)v;
        p = (*end == ',') ? end + 1 : end;
    }
    return n;
}

static int compare_long(const void *a, const void *b) {
    long x = *(const long *)a, y = *(const long *)b;
    return (x > y) - (x < y);
}

/* "vr=value,..." applied with fmi2SetInteger (real = 0) or fmi2SetReal (real = 1). */
static int apply_params(fmi2Component c, const char *p, int real, fmi2SetIntegerTYPE *set_int,
                        fmi2SetRealTYPE *set_real) {
    while (*p) {
        char *end;
        fmi2ValueReference vr = (fmi2ValueReference)strtoul(p, &end, 10);
        fmi2Status st;
        if (*end != '=') {
            fprintf(stderr, "PARAMS: expected vr=value at '%s'\n", p);
            return 2;
        }
        if (real) {
            fmi2Real value = strtod(end + 1, &end);
            st = set_real(c, &vr, 1, &value);
        } else {
            fmi2Integer value = (fmi2Integer)strtol(end + 1, &end, 10);
            st = set_int(c, &vr, 1, &value);
        }
        if (st > fmi2Warning) {
            fprintf(stderr, "setting parameter %u failed\n", vr);
            return 1;
        }
        p = (*end == ',') ? end + 1 : end;
    }
    return 0;
}

static void report(const char *label, long *samples, long n_samples, double total) {
    double mean = 0.0;
    long i;
    qsort(samples, (size_t)n_samples, sizeof(long), compare_long);
    for (i = 0; i < n_samples; i++) {
        mean += (double)samples[i];
    }
    mean /= (double)n_samples;
    printf("%ssteps %ld median_ns %ld p99_ns %ld mean_ns %.0f min_ns %ld checksum %.6g\n", label,
           n_samples, samples[n_samples / 2], samples[(long)(0.99 * (double)(n_samples - 1))], mean,
           samples[0], total);
}

static double *read_rows(const char *path, int width, int *rows) {
    FILE *f = fopen(path, "r");
    double *data = NULL;
    int cap = 0, n = 0;
    char line[4096];
    if (f == NULL) {
        perror(path);
        return NULL;
    }
    while (fgets(line, sizeof(line), f) != NULL) {
        char *p = line;
        int j;
        if (n == cap) {
            cap = cap ? 2 * cap : 1024;
            data = (double *)realloc(data, (size_t)cap * (size_t)width * sizeof(double));
            if (data == NULL) {
                fclose(f);
                return NULL;
            }
        }
        for (j = 0; j < width; j++) {
            char *end;
            data[n * width + j] = strtod(p, &end);
            if (end == p) {
                fprintf(stderr, "%s: row %d has fewer than %d numbers\n", path, n + 1, width);
                fclose(f);
                free(data);
                return NULL;
            }
            p = (*end == ',') ? end + 1 : end;
        }
        n++;
    }
    fclose(f);
    *rows = n;
    return data;
}


static long now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (long)ts.tv_sec * 1000000000L + ts.tv_nsec;
}

#define LOAD(name)                                                                                 \
    name##TYPE *name = NULL;                                                                       \
    *(void **)(&name) = dlsym(lib, #name);                                                         \
    if (name == NULL) {                                                                            \
        fprintf(stderr, "%s: missing %s\n", argv[1], #name);                                       \
        return 1;                                                                                  \
    }

int main(int argc, char **argv) {
    fmi2ValueReference in_vrs[MAX_VRS], out_vrs[MAX_VRS];
    fmi2Real out[MAX_VRS];
    fmi2CallbackFunctions callbacks = {quiet_logger, calloc, free, NULL, NULL};
    int n_in, n_out, rows = 0, passes, pass, k, j, n_inst;
    double h, *inputs, *inputs2, total[2] = {0.0, 0.0};
    long *samples[2] = {NULL, NULL};
    long n_samples[2] = {0, 0};
    void *lib;

    if (argc < 8 || argc > 11) {
        fprintf(stderr,
                "usage: %s BINARY.so GUID INPUTS.csv STEP_SIZE PASSES IN_VRS OUT_VRS [INT_PARAMS "
                "[REAL_PARAMS [INPUTS2.csv]]]\n",
                argv[0]);
        return 2;
    }
    n_inst = argc >= 10 ? 2 : 1;
    h = strtod(argv[4], NULL);
    passes = atoi(argv[5]);
    n_in = parse_vrs(argv[6], in_vrs);
    n_out = parse_vrs(argv[7], out_vrs);
    if (!(h > 0.0) || passes < 1 || n_in < 1 || n_out < 1) {
        fprintf(stderr, "bad STEP_SIZE, PASSES or value references\n");
        return 2;
    }
    inputs = read_rows(argv[3], n_in, &rows);
    if (inputs == NULL || rows == 0) {
        return 1;
    }
    inputs2 = inputs;
    if (argc == 11) {
        int rows2 = 0;
        inputs2 = read_rows(argv[10], n_in, &rows2);
        if (inputs2 == NULL || rows2 != rows) {
            fprintf(stderr, "INPUTS2.csv must have as many rows as INPUTS.csv\n");
            return 1;
        }
    }
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "%s\n", dlerror());
        return 1;
    }
    {
        LOAD(fmi2Instantiate)
        LOAD(fmi2SetupExperiment)
        LOAD(fmi2EnterInitializationMode)
        LOAD(fmi2ExitInitializationMode)
        LOAD(fmi2SetReal)
        LOAD(fmi2SetInteger)
        LOAD(fmi2GetReal)
        LOAD(fmi2DoStep)
        LOAD(fmi2Reset)
        LOAD(fmi2FreeInstance)
        fmi2Component c[2] = {NULL, NULL};
        for (j = 0; j < n_inst; j++) {
            c[j] = fmi2Instantiate(j == 0 ? "bench" : "variant", fmi2CoSimulation, argv[2], "",
                                   &callbacks, fmi2False, fmi2False);
            if (c[j] == NULL) {
                fprintf(stderr, "fmi2Instantiate failed (GUID?)\n");
                return 1;
            }
            samples[j] = (long *)malloc(sizeof(long) * (size_t)rows * (size_t)passes);
            if (samples[j] == NULL) {
                return 1;
            }
        }
        for (pass = 0; pass < passes; pass++) {
            double t = 0.0;
            for (j = 0; j < n_inst; j++) {
                int rc;
                if (pass > 0) {
                    fmi2Reset(c[j]);
                }
                fmi2SetupExperiment(c[j], fmi2False, 0.0, 0.0, fmi2False, 0.0);
                if (argc >= 9 &&
                    (rc = apply_params(c[j], argv[8], 0, fmi2SetInteger, fmi2SetReal)) != 0) {
                    return rc;
                }
                if (j == 1 &&
                    (rc = apply_params(c[j], argv[9], 1, fmi2SetInteger, fmi2SetReal)) != 0) {
                    return rc;
                }
                if (fmi2EnterInitializationMode(c[j]) > fmi2Warning ||
                    fmi2ExitInitializationMode(c[j]) > fmi2Warning) {
                    fprintf(stderr, "initialization failed\n");
                    return 1;
                }
            }
            for (k = 0; k < rows; k++) {
                for (j = 0; j < n_inst; j++) {
                    long t0 = now_ns(), t1;
                    const double *row = (j == 0 ? inputs : inputs2) + k * n_in;
                    if (fmi2SetReal(c[j], in_vrs, (size_t)n_in, row) > fmi2Warning ||
                        fmi2GetReal(c[j], out_vrs, (size_t)n_out, out) > fmi2Warning ||
                        fmi2DoStep(c[j], t, h, fmi2True) > fmi2Warning) {
                        fprintf(stderr, "FMI call failed at step %d\n", k);
                        return 1;
                    }
                    t1 = now_ns();
                    samples[j][n_samples[j]++] = t1 - t0;
                    total[j] += out[0];
                }
                t += h;
            }
        }
        for (j = 0; j < n_inst; j++) {
            fmi2FreeInstance(c[j]);
        }
    }
    report("", samples[0], n_samples[0], total[0]);
    if (n_inst == 2) {
        report("variant ", samples[1], n_samples[1], total[1]);
    }
    free(samples[0]);
    free(samples[1]);
    if (inputs2 != inputs) {
        free(inputs2);
    }
    free(inputs);
    return 0;
}
