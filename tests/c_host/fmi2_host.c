/*
 * Minimal FMI 2.0 co-simulation host for the tests (a non-Python process).
 *
 * Compiled against the standard's headers (fmi2FunctionTypes.h, shipped by fmpy in
 * fmpy/c-code). It dlopens <fmu_dir>/binaries/linux64/<modelIdentifier>.so and runs
 * TRIALS trials of STEPS steps of size H, in the order the standard gives:
 *
 *   fmi2Instantiate
 *   for each trial:
 *     fmi2SetupExperiment, fmi2SetInteger(samples = STEPS),
 *     fmi2EnterInitializationMode, fmi2ExitInitializationMode,
 *     fmi2GetInteger(trial), STEPS x (fmi2DoStep, fmi2GetReal(m[1..3])),
 *     fmi2Terminate, fmi2Reset (between trials)
 *   fmi2FreeInstance, dlclose
 *
 * Inputs are left at their start values (zero). For each trial it prints one line
 *   trial=<k> index=<controller's trial output> feedforward=<sum over steps of m[1]+m[2]+m[3]>
 * and the FMU's log messages as "LOG <status> <category>: <message>". The resource URI is
 * an RFC 8089 file: URI, percent-encoded (as fmpy's Path.as_uri()).
 *
 * Usage: fmi2_host FMU_DIR MODEL_ID GUID TRIALS STEPS H VR_TRIAL VR_M1,VR_M2,VR_M3 VR_SAMPLES
 * Environment: FMI2_HOST_LOGGING=1 instantiates with loggingOn = fmi2True;
 *              FMI2_HOST_NAME=<name> is the instance name (default "controller");
 *              FMI2_HOST_STEPS_PER_CALL=<k> makes every doStep k samples long (k * H).
 * Exit status: 0 all calls OK, 2 fmi2Instantiate returned NULL, 3 another call failed, 1 usage.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    (void)instance;
    va_list ap;
    va_start(ap, message);
    printf("LOG %d %s: ", (int)status, category ? category : "");
    vprintf(message, ap);
    printf("\n");
    va_end(ap);
    fflush(stdout);
}

/* percent-encode a path into a file: URI (unreserved characters and '/' stay) */
static void file_uri(const char *path, char *out, size_t size)
{
    static const char hex[] = "0123456789ABCDEF";
    size_t j = (size_t)snprintf(out, size, "file://");
    for (const unsigned char *p = (const unsigned char *)path; *p && j + 4 < size; p++) {
        if ((*p >= 'A' && *p <= 'Z') || (*p >= 'a' && *p <= 'z') || (*p >= '0' && *p <= '9') ||
            strchr("-._~/", *p)) {
            out[j++] = (char)*p;
        } else {
            out[j++] = '%';
            out[j++] = hex[*p >> 4];
            out[j++] = hex[*p & 15];
        }
    }
    out[j] = '\0';
}

#define LOAD(name)                                                          \
    name##TYPE *name = (name##TYPE *)dlsym(lib, #name);                     \
    if (!name) {                                                            \
        fprintf(stderr, "missing symbol %s\n", #name);                      \
        return 3;                                                           \
    }

#define CHECK(call)                                                         \
    do {                                                                    \
        fmi2Status s_ = (call);                                             \
        if (s_ > fmi2Warning) {                                             \
            fprintf(stderr, "%s returned %d\n", #call, (int)s_);            \
            return 3;                                                       \
        }                                                                   \
    } while (0)

int main(int argc, char **argv)
{
    if (argc != 10) {
        fprintf(stderr, "usage: %s FMU_DIR MODEL_ID GUID TRIALS STEPS H VR_TRIAL VR_M1,VR_M2,VR_M3 VR_SAMPLES\n", argv[0]);
        return 1;
    }
    const char *dir = argv[1], *id = argv[2], *guid = argv[3];
    int trials = atoi(argv[4]), steps = atoi(argv[5]);
    double h = strtod(argv[6], NULL);
    fmi2ValueReference vr_trial = (fmi2ValueReference)strtoul(argv[7], NULL, 10);
    fmi2ValueReference vr_m[3];
    if (sscanf(argv[8], "%u,%u,%u", &vr_m[0], &vr_m[1], &vr_m[2]) != 3) return 1;
    fmi2ValueReference vr_samples = (fmi2ValueReference)strtoul(argv[9], NULL, 10);

    char path[4096], resources[4096], uri[12400];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    snprintf(resources, sizeof resources, "%s/resources", dir);
    file_uri(resources, uri, sizeof uri);
    const char *logging = getenv("FMI2_HOST_LOGGING"), *name = getenv("FMI2_HOST_NAME");
    const char *per_call = getenv("FMI2_HOST_STEPS_PER_CALL");
    int k_steps = per_call ? atoi(per_call) : 1;
    if (k_steps < 1) k_steps = 1;
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen %s: %s\n", path, dlerror());
        return 3;
    }
    LOAD(fmi2GetVersion) LOAD(fmi2GetTypesPlatform) LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment)
    LOAD(fmi2SetInteger) LOAD(fmi2GetInteger) LOAD(fmi2GetReal) LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode) LOAD(fmi2DoStep) LOAD(fmi2Terminate) LOAD(fmi2Reset)
    LOAD(fmi2FreeInstance)

    printf("version=%s platform=%s\n", fmi2GetVersion(), fmi2GetTypesPlatform());
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate(name && name[0] ? name : "controller", fmi2CoSimulation, guid, uri,
                                      &callbacks, fmi2False, logging && logging[0] == '1');
    if (!c) {
        printf("instantiate returned NULL\n");
        return 2;
    }
    for (int k = 0; k < trials; k++) {
        fmi2Integer samples = steps, index = -1;
        CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2True, steps * h));
        CHECK(fmi2SetInteger(c, &vr_samples, 1, &samples));
        CHECK(fmi2EnterInitializationMode(c));
        CHECK(fmi2ExitInitializationMode(c));
        CHECK(fmi2GetInteger(c, &vr_trial, 1, &index));
        double feedforward = 0.0, t = 0.0;
        for (int j = 0; j < steps; j += k_steps) {
            fmi2Real m[3];
            CHECK(fmi2DoStep(c, t, k_steps * h, fmi2True));
            t = (j + k_steps) * h;
            CHECK(fmi2GetReal(c, vr_m, 3, m));
            feedforward += m[0] + m[1] + m[2];
        }
        printf("trial=%d index=%d feedforward=%.17g\n", k, (int)index, feedforward);
        fflush(stdout);
        CHECK(fmi2Terminate(c));
        if (k + 1 < trials) CHECK(fmi2Reset(c));
    }
    fmi2FreeInstance(c);
    dlclose(lib); /* as hosts unload an FMU's library when done with it */
    return 0;
}
