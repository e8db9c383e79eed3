/*
 * Minimal FMI 3.0 co-simulation host for the tests (a non-Python process).
 *
 * Compiled against the standard's headers (fmi3FunctionTypes.h, shipped by fmpy in
 * fmpy/c-code). It dlopens <fmu_dir>/binaries/x86_64-linux/<modelIdentifier>.so and runs
 * TRIALS trials of STEPS samples of size H, in the order the standard gives:
 *
 *   fmi3InstantiateCoSimulation
 *   for each trial:
 *     fmi3EnterConfigurationMode, fmi3SetUInt64(samples = STEPS), fmi3ExitConfigurationMode,
 *     fmi3EnterInitializationMode, fmi3ExitInitializationMode,
 *     fmi3GetInt32(trial), STEPS / k x (fmi3DoStep of k samples, fmi3GetFloat64(m: 3 values)),
 *     fmi3GetFloat64(m_profile: 3 x STEPS values),
 *     fmi3Terminate, fmi3Reset (between trials)
 *   fmi3FreeInstance, dlclose
 *
 * Inputs are left at their start values (zero). For each trial it prints one line
 *   trial=<k> index=<trial output> feedforward=<sum over steps of m[1]+m[2]+m[3]>
 *   profile=<sum of m_profile after the trial> first=<m_profile[1][1]> last=<m_profile[3][N]>
 * and the FMU's log messages as "LOG <status> <category>: <message>". The resource path is
 * the FMU's resources folder with a trailing '/', as FMI 3.0 asks.
 *
 * Usage: fmi3_host FMU_DIR MODEL_ID TOKEN TRIALS STEPS H VR_TRIAL VR_M VR_SAMPLES VR_PROFILE
 * Environment: FMI3_HOST_LOGGING=1 instantiates with loggingOn = fmi3True;
 *              FMI3_HOST_NAME=<name> is the instance name (default "controller");
 *              FMI3_HOST_STEPS_PER_CALL=<k> makes every doStep k samples long (k * H).
 * Exit status: 0 all calls OK, 2 instantiation returned NULL, 3 another call failed, 1 usage.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3FunctionTypes.h"

static void log_message(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    (void)env;
    printf("LOG %d %s: %s\n", (int)status, category ? category : "", message ? message : "");
    fflush(stdout);
}

#define LOAD(name)                                                          \
    name##TYPE *name = (name##TYPE *)dlsym(lib, #name);                     \
    if (!name) {                                                            \
        fprintf(stderr, "missing symbol %s\n", #name);                      \
        return 3;                                                           \
    }

#define CHECK(call)                                                         \
    do {                                                                    \
        fmi3Status s_ = (call);                                             \
        if (s_ > fmi3Warning) {                                             \
            fprintf(stderr, "%s returned %d\n", #call, (int)s_);            \
            return 3;                                                       \
        }                                                                   \
    } while (0)

int main(int argc, char **argv)
{
    if (argc != 11) {
        fprintf(stderr, "usage: %s FMU_DIR MODEL_ID TOKEN TRIALS STEPS H VR_TRIAL VR_M VR_SAMPLES VR_PROFILE\n",
                argv[0]);
        return 1;
    }
    const char *dir = argv[1], *id = argv[2], *token = argv[3];
    int trials = atoi(argv[4]), steps = atoi(argv[5]);
    double h = strtod(argv[6], NULL);
    fmi3ValueReference vr_trial = (fmi3ValueReference)strtoul(argv[7], NULL, 10);
    fmi3ValueReference vr_m = (fmi3ValueReference)strtoul(argv[8], NULL, 10);
    fmi3ValueReference vr_samples = (fmi3ValueReference)strtoul(argv[9], NULL, 10);
    fmi3ValueReference vr_profile = (fmi3ValueReference)strtoul(argv[10], NULL, 10);
    if (steps < 1 || trials < 1) return 1;

    char path[4096], resources[4096];
    snprintf(path, sizeof path, "%s/binaries/x86_64-linux/%s.so", dir, id);
    snprintf(resources, sizeof resources, "%s/resources/", dir);
    const char *logging = getenv("FMI3_HOST_LOGGING"), *name = getenv("FMI3_HOST_NAME");
    const char *per_call = getenv("FMI3_HOST_STEPS_PER_CALL");
    int k_steps = per_call ? atoi(per_call) : 1;
    if (k_steps < 1) k_steps = 1;
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen %s: %s\n", path, dlerror());
        return 3;
    }
    LOAD(fmi3GetVersion) LOAD(fmi3InstantiateCoSimulation) LOAD(fmi3EnterConfigurationMode)
    LOAD(fmi3ExitConfigurationMode) LOAD(fmi3SetUInt64) LOAD(fmi3GetInt32) LOAD(fmi3GetFloat64)
    LOAD(fmi3EnterInitializationMode) LOAD(fmi3ExitInitializationMode) LOAD(fmi3DoStep) LOAD(fmi3Terminate)
    LOAD(fmi3Reset) LOAD(fmi3FreeInstance)

    printf("version=%s\n", fmi3GetVersion());
    fmi3Instance c = fmi3InstantiateCoSimulation(name && name[0] ? name : "controller", token, resources,
                                                 fmi3False, logging && logging[0] == '1', fmi3False, fmi3False,
                                                 NULL, 0, NULL, log_message, NULL);
    if (!c) {
        printf("instantiate returned NULL\n");
        return 2;
    }
    double *profile = malloc(3 * (size_t)steps * sizeof *profile);
    if (!profile) return 3;
    for (int k = 0; k < trials; k++) {
        fmi3UInt64 samples = (fmi3UInt64)steps;
        fmi3Int32 index = -1;
        CHECK(fmi3EnterConfigurationMode(c));
        CHECK(fmi3SetUInt64(c, &vr_samples, 1, &samples, 1));
        CHECK(fmi3ExitConfigurationMode(c));
        CHECK(fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3True, steps * h));
        CHECK(fmi3ExitInitializationMode(c));
        CHECK(fmi3GetInt32(c, &vr_trial, 1, &index, 1));
        double feedforward = 0.0, t = 0.0;
        for (int j = 0; j < steps; j += k_steps) {
            fmi3Float64 m[3], last = 0.0;
            fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
            CHECK(fmi3DoStep(c, t, k_steps * h, fmi3True, &event, &terminate, &early, &last));
            if (terminate || early || event) {
                fprintf(stderr, "doStep at t = %g: terminate=%d early=%d event=%d\n", t, terminate, early, event);
                return 3;
            }
            t = (j + k_steps) * h;
            CHECK(fmi3GetFloat64(c, &vr_m, 1, m, 3));
            feedforward += m[0] + m[1] + m[2];
        }
        CHECK(fmi3GetFloat64(c, &vr_profile, 1, profile, 3 * (size_t)steps));
        double sum = 0.0;
        for (int i = 0; i < 3 * steps; i++) sum += profile[i];
        printf("trial=%d index=%d feedforward=%.17g profile=%.17g first=%.17g last=%.17g\n", k, (int)index,
               feedforward, sum, profile[0], profile[3 * steps - 1]);
        fflush(stdout);
        CHECK(fmi3Terminate(c));
        if (k + 1 < trials) CHECK(fmi3Reset(c));
    }
    free(profile);
    fmi3FreeInstance(c);
    dlclose(lib); /* as hosts unload an FMU's library when done with it */
    return 0;
}
