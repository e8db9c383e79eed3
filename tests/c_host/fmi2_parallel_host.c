/*
 * FMI 2.0 co-simulation host that uses several FMUs from several threads at once (a
 * non-Python process), as a parallel master does (libcosim instantiates and steps its
 * slaves on worker threads).
 *
 * Compiled against the standard's headers (fmi2FunctionTypes.h, shipped by fmpy in
 * fmpy/c-code). For each of ROUNDS rounds it starts one new thread per FMU; the threads
 * wait at a barrier and then, all at once, each
 *
 *   dlopens <fmu_dir>/binaries/linux64/<modelIdentifier>.so,
 *   fmi2Instantiate (instance name "<modelIdentifier>-<round>-<thread>"), fmi2SetupExperiment,
 *   fmi2EnterInitializationMode, fmi2ExitInitializationMode,
 *   STEPS x fmi2DoStep(H), fmi2Terminate, fmi2FreeInstance, dlclose,
 *
 * and ends. So the first round starts Python from several FMU libraries at the same
 * time, and later rounds load the libraries again on threads Python has not seen.
 * Prints "round <r> ok" after each round, the FMUs' log messages as "LOG <status>: ...".
 *
 * Usage: fmi2_parallel_host ROUNDS STEPS H FMU_DIR MODEL_ID GUID [FMU_DIR MODEL_ID GUID ...]
 * Exit status: 0 all calls OK, 2 fmi2Instantiate returned NULL, 3 another call failed, 1 usage.
 */
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"

#define MAX_FMUS 8

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    (void)instance;
    (void)category;
    va_list ap;
    va_start(ap, message);
    flockfile(stdout);
    printf("LOG %d: ", (int)status);
    vprintf(message, ap);
    printf("\n");
    funlockfile(stdout);
    va_end(ap);
}

typedef struct {
    const char *dir, *id, *guid;
    int round, index, steps, rc;
    double h;
    pthread_barrier_t *barrier;
} job_t;

#define LOAD(name)                                                          \
    name##TYPE *name = (name##TYPE *)dlsym(lib, #name);                     \
    if (!name) {                                                            \
        fprintf(stderr, "missing symbol %s\n", #name);                      \
        j->rc = 3;                                                          \
        dlclose(lib);                                                       \
        return NULL;                                                        \
    }

static void *run_fmu(void *arg)
{
    job_t *j = arg;
    char path[4096], uri[4200], name[256];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", j->dir, j->id);
    snprintf(uri, sizeof uri, "file://%s/resources", j->dir);
    snprintf(name, sizeof name, "%s-%d-%d", j->id, j->round, j->index);
    pthread_barrier_wait(j->barrier);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen %s: %s\n", path, dlerror());
        j->rc = 3;
        return NULL;
    }
    LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode) LOAD(fmi2DoStep) LOAD(fmi2Terminate) LOAD(fmi2FreeInstance)
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate(name, fmi2CoSimulation, j->guid, uri, &callbacks, fmi2False,
                                      fmi2False);
    if (!c) {
        j->rc = 2;
        dlclose(lib);
        return NULL;
    }
    if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning ||
        fmi2EnterInitializationMode(c) > fmi2Warning || fmi2ExitInitializationMode(c) > fmi2Warning)
        j->rc = 3;
    for (int k = 0; k < j->steps && !j->rc; k++)
        if (fmi2DoStep(c, k * j->h, j->h, fmi2True) > fmi2Warning) j->rc = 3;
    if (!j->rc && fmi2Terminate(c) > fmi2Warning) j->rc = 3;
    fmi2FreeInstance(c);
    dlclose(lib);
    return NULL;
}

int main(int argc, char **argv)
{
    if (argc < 7 || (argc - 4) % 3 != 0 || (argc - 4) / 3 > MAX_FMUS) {
        fprintf(stderr, "usage: %s ROUNDS STEPS H FMU_DIR MODEL_ID GUID [FMU_DIR MODEL_ID GUID ...]\n",
                argv[0]);
        return 1;
    }
    int rounds = atoi(argv[1]), steps = atoi(argv[2]), n = (argc - 4) / 3;
    double h = strtod(argv[3], NULL);
    for (int r = 0; r < rounds; r++) {
        pthread_barrier_t barrier;
        pthread_barrier_init(&barrier, NULL, (unsigned)n);
        job_t jobs[MAX_FMUS];
        pthread_t threads[MAX_FMUS];
        for (int i = 0; i < n; i++) {
            jobs[i] = (job_t){argv[4 + 3 * i], argv[5 + 3 * i], argv[6 + 3 * i], r, i, steps, 0, h, &barrier};
            pthread_create(&threads[i], NULL, run_fmu, &jobs[i]);
        }
        int rc = 0;
        for (int i = 0; i < n; i++) {
            pthread_join(threads[i], NULL);
            if (jobs[i].rc > rc) rc = jobs[i].rc;
        }
        pthread_barrier_destroy(&barrier);
        if (rc) {
            printf("round %d failed (%d)\n", r, rc);
            return rc;
        }
        printf("round %d ok\n", r);
        fflush(stdout);
    }
    return 0;
}
