/*
 * osp_host.c -- run an OSP system or SSP archive through libcosim's C API, no Python.
 *
 * Usage: osp_host LIBCOSIMC_SO CONFIG N_STEPS EVERY INSTANCE.VARIABLE ...
 *
 * Loads libcosimc (the library inside the libcosimpy wheel; its headers are not shipped, so the
 * few prototypes used are declared here as in libcosimc's cosim.h), creates the execution from
 * CONFIG (an OspSystemStructure.xml, or an .ssp archive; libcosim's fixedStep master with the
 * base step from the file), adds a last-value observer,
 * steps N_STEPS base steps and after every EVERY-th step prints the step number and the listed
 * Real variables in %a. Exit status: 0 done, 1 usage, 2 libcosimc or a name not found,
 * 3 a libcosim call failed (its last error message on stderr).
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define NAME_MAX_SIZE 1024 /* SLAVE_NAME_MAX_SIZE */
#define MAXV 64

typedef struct { char name[NAME_MAX_SIZE]; int index; } SlaveInfo;
typedef struct {
    char name[NAME_MAX_SIZE];
    uint32_t reference;
    int type, causality, variability;
} VariableDescription;

typedef void *(*ExecFromOsp)(const char *, int, int64_t);
typedef void *(*ObserverCreate)(void);
typedef int (*AddObserver)(void *, void *);
typedef int (*Step)(void *, size_t);
typedef int (*NumSlaves)(void *);
typedef int (*SlaveInfos)(void *, SlaveInfo *, size_t);
typedef int (*NumVars)(void *, int);
typedef int (*Vars)(void *, int, VariableDescription *, size_t);
typedef int (*GetReal)(void *, int, const uint32_t *, size_t, double *);
typedef int (*Destroy)(void *);
typedef const char *(*LastError)(void);
typedef int (*LogLevel)(int);

static void *lib;

static void *need(const char *name) {
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "dlsym %s: %s\n", name, dlerror());
        exit(2);
    }
    return f;
}

static int fail(const char *what) {
    fprintf(stderr, "%s failed: %s\n", what, ((LastError)need("cosim_last_error_message"))());
    return 3;
}

int main(int argc, char **argv) {
    int slave[MAXV], nv = argc - 5, i, j, n_slaves;
    uint32_t ref[MAXV];
    double y;
    long n_steps, every, k;
    void *ex, *obs;
    SlaveInfo *infos;
    if (argc < 6 || nv > MAXV) {
        fprintf(stderr, "usage: osp_host LIBCOSIMC_SO CONFIG N_STEPS EVERY INSTANCE.VARIABLE ...\n");
        return 1;
    }
    if (!(lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL))) {
        fprintf(stderr, "dlopen %s: %s\n", argv[1], dlerror());
        return 2;
    }
    n_steps = strtol(argv[3], NULL, 10);
    every = strtol(argv[4], NULL, 10);
    ((LogLevel)need("cosim_log_set_output_level"))(4); /* errors only */
    {
        size_t len = strlen(argv[2]);
        const char *create = len > 4 && !strcmp(argv[2] + len - 4, ".ssp")
                                 ? "cosim_ssp_execution_create" : "cosim_osp_config_execution_create";
        if (!(ex = ((ExecFromOsp)need(create))(argv[2], 0, 0))) return fail(create);
    }
    obs = ((ObserverCreate)need("cosim_last_value_observer_create"))();
    if (!obs || ((AddObserver)need("cosim_execution_add_observer"))(ex, obs) != 0)
        return fail("cosim_execution_add_observer");
    n_slaves = ((NumSlaves)need("cosim_execution_get_num_slaves"))(ex);
    infos = calloc((size_t)n_slaves, sizeof *infos);
    if (((SlaveInfos)need("cosim_execution_get_slave_infos"))(ex, infos, (size_t)n_slaves) != 0)
        return fail("cosim_execution_get_slave_infos");
    for (i = 0; i < nv; i++) {
        char *dot = strchr(argv[5 + i], '.');
        int s = -1, found = 0;
        if (!dot) return 1;
        *dot = '\0';
        for (j = 0; j < n_slaves; j++)
            if (!strcmp(infos[j].name, argv[5 + i])) s = infos[j].index;
        if (s >= 0) {
            int n = ((NumVars)need("cosim_slave_get_num_variables"))(ex, s);
            VariableDescription *vd = calloc((size_t)n, sizeof *vd);
            ((Vars)need("cosim_slave_get_variables"))(ex, s, vd, (size_t)n);
            for (j = 0; j < n; j++)
                if (!strcmp(vd[j].name, dot + 1)) { ref[i] = vd[j].reference; found = 1; }
            free(vd);
        }
        if (!found) {
            fprintf(stderr, "no variable %s.%s in %s\n", argv[5 + i], dot + 1, argv[2]);
            return 2;
        }
        slave[i] = s;
    }
    for (k = 1; k <= n_steps; k++) {
        if (((Step)need("cosim_execution_step"))(ex, 1) != 0) return fail("cosim_execution_step");
        if (k % every) continue;
        printf("%ld", k);
        for (i = 0; i < nv; i++) {
            if (((GetReal)need("cosim_observer_slave_get_real"))(obs, slave[i], &ref[i], 1, &y) != 0)
                return fail("cosim_observer_slave_get_real");
            printf(" %a", y);
        }
        printf("\n");
    }
    ((Destroy)need("cosim_execution_destroy"))(ex);
    ((Destroy)need("cosim_observer_destroy"))(obs);
    free(infos);
    fflush(stdout);
    return 0;
}
