/*
 * fmi3_functions.c -- the FMI 3.0 co-simulation functions of the FMUs, implemented over
 * the embedded (or the host's) CPython: the FMI 3 FMUs' binaries/x86_64-linux/<id>.so.
 *
 * The slaves are pythonfmu3 slaves (pythonfmu3.Fmi3Slave subclasses); pythonfmu3 builds them
 * and their modelDescription.xml. This file does what pythonfmu3's C++ export library would
 * do at run time -- which is therefore never loaded -- the way fmi2_functions.c does it for
 * FMI 2, on the same runtime (python_runtime.c):
 *
 *  - every function checks its instance, its arguments and the FMI 3 state machine of a
 *    co-simulation FMU without event mode (Instantiated, Configuration Mode, Initialization
 *    Mode, Step Mode, Terminated) before anything reaches Python: unknown value references,
 *    a variable of another type, nValues that do not match the variables' sizes (arrays:
 *    their structural parameters' current values), an output, a fixed parameter after
 *    initialisation, a structural parameter outside Configuration Mode, NULL arrays,
 *    non-UTF-8 strings, NaN or non-positive step sizes, an FMU state this FMU did not
 *    make: fmi3Error with a message naming what was wrong; nothing is changed;
 *  - a Python exception in the slave becomes fmi3Error with its text (and traceback when
 *    logging is on); the instance stays usable; fmi3Fatal is never returned;
 *  - messages of status Warning and worse always reach the host's logMessage; the others
 *    when logging is on (loggingOn, fmi3SetDebugLogging and its categories);
 *  - a slave method's result gives the status (lic_result_status): doStep's False is
 *    fmi3Discard (with terminateSimulation = true and lastSuccessfulTime = the step's
 *    start), fmu_common.protocol.ERROR is fmi3Error;
 *  - fmi3Reset builds a new slave object, as pythonfmu3 does (the slaves rely on it);
 *  - instances of a slave class with exclusive_instance_name (the controller) cannot share
 *    an instance name while both live (bridge.py), also across FMI versions;
 *  - fmi3FreeInstance of an initialised, not terminated instance calls the slave's
 *    terminate() first (it releases the controller's memory file);
 *  - the resource path is a plain path (FMI 3); a file: URI some hosts still pass is
 *    decoded; Python is never finalized (python_runtime.c).
 */
#ifndef _GNU_SOURCE
#define _GNU_SOURCE
#endif
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#ifdef LIC_FMI3_STANDARD_HEADERS
#include "fmi3Functions.h" /* the standard's prototypes: a conformance check of every signature */
#else
#include "fmi3_loader_types.h"
#endif
#include "python_runtime.h"

#define EXPORT __attribute__((visibility("default")))
#define P lic_py
#define INSTANCE_MAGIC 0x4c494333u /* "LIC3" */
#define STATE_MAGIC 0x4c495333u    /* "LIS3" */
#define TEXT_SIZE 8192
#define VR_CACHE 8
#define MAX_VARIABLES (1u << 20)
#define MAX_ERRORS_ON_STDERR 20

enum { M_INSTANTIATED, M_CONFIGURATION, M_INIT, M_STEP, M_TERMINATED };
static const char *const MODE_TEXT[] = {
    "the instance is instantiated, not initialised (call fmi3EnterInitializationMode and "
    "fmi3ExitInitializationMode first)",
    "the instance is in Configuration Mode (call fmi3ExitConfigurationMode first)",
    "the instance is in Initialization Mode (call fmi3ExitInitializationMode first)",
    "the instance is initialised (Step Mode)",
    "the instance is terminated (call fmi3Reset to run again)"};

/* type codes of bridge.FMI3_TYPE_CODES */
enum { T_FLOAT64, T_INT32, T_UINT64, T_BOOLEAN, T_STRING, T_FLOAT32, T_INT8, T_UINT8, T_INT16, T_UINT16,
       T_UINT32, T_INT64, T_BINARY, T_CLOCK, NTYPES };
static const char *const TYPE_NAME[] = {"Float64", "Int32", "UInt64", "Boolean", "String", "Float32", "Int8",
                                        "UInt8", "Int16", "UInt16", "UInt32", "Int64", "Binary", "Clock"};
enum { C_PARAMETER, C_CALCULATED, C_INPUT, C_OUTPUT, C_LOCAL, C_INDEPENDENT, C_STRUCTURAL };
enum { V_CONSTANT, V_FIXED, V_TUNABLE, V_DISCRETE, V_CONTINUOUS };

/* the slave's methods for the five types the layer serves, and doStep, looked up once per
 * slave object */
enum { GET_FLOAT64, GET_INT32, GET_UINT64, GET_BOOLEAN, GET_STRING, SET_FLOAT64, SET_INT32, SET_UINT64,
       SET_BOOLEAN, SET_STRING, DO_STEP, NMETHODS };
#define SERVED 5 /* T_FLOAT64 .. T_STRING */
static const char *const METHOD[] = {"get_float64", "get_int32", "get_uint64", "get_boolean", "get_string",
                                     "set_float64", "set_int32", "set_uint64", "set_boolean", "set_string",
                                     "do_step"};

typedef struct {
    signed char present, type, causality, variability, settable;
    size_t size; /* values the variable has now */
    char *name;
} var_t;

typedef struct {
    size_t n;
    fmi3ValueReference *vrs;
    PyObj tuple, args;
} vr_entry_t;

typedef struct instance {
    unsigned int magic;
    struct instance *next;
    char *name;
    fmi3LogMessageCallback logger;
    fmi3InstanceEnvironment env;
    int logging_on;
    char **categories;
    size_t ncategories;
    int mode;
    int visible;
    char resources[PATH_MAX];
    PyObj cls, slave, queue, token;
    PyObj method[NMETHODS];
    var_t *vars;
    size_t nvars;
    vr_entry_t cache[VR_CACHE];
    int cache_next;
    PyObj strings; /* the bytes behind the last fmi3GetString's pointers */
    int errors_on_stderr;
} instance_t;

typedef struct state {
    unsigned int magic;
    struct state *next;
    instance_t *owner;
    int mode;
    PyObj object, bytes;
} state_t;

static pthread_mutex_t g_lock = PTHREAD_MUTEX_INITIALIZER;
static instance_t *g_instances = NULL;
static state_t *g_states = NULL;
static PyObj g_class = NULL;
static char g_class_resources[PATH_MAX];

static fmi3Status call_slave(instance_t *in, const char *function, const char *method, PyObj args, int if_false);

/* ---------------------------------------------------------------------------------- */
/* instances, logging                                                                 */

static instance_t *lookup(fmi3Instance c)
{
    if (!c) return NULL;
    pthread_mutex_lock(&g_lock);
    instance_t *in = g_instances;
    while (in && (void *)in != c) in = in->next;
    pthread_mutex_unlock(&g_lock);
    return in && in->magic == INSTANCE_MAGIC ? in : NULL;
}

static const char *category_of(fmi3Status s)
{
    switch (s) {
    case fmi3Warning: return "logStatusWarning";
    case fmi3Discard: return "logStatusDiscard";
    case fmi3Error: return "logStatusError";
    case fmi3Fatal: return "logStatusFatal";
    default: return "logAll";
    }
}

static int category_enabled(const instance_t *in, const char *category)
{
    if (in->ncategories == 0) return 1;
    for (size_t i = 0; i < in->ncategories; i++)
        if (in->categories[i] && (strcmp(in->categories[i], category ? category : "") == 0 ||
                                  strcmp(in->categories[i], "logAll") == 0))
            return 1;
    return 0;
}

/* to the host's logMessage: Warning and worse always, the rest when logging is on; in a host
 * that is not a Python process errors also go to stderr (the first 20 of an instance) */
static void emit(instance_t *in, fmi3Status s, const char *category, const char *text)
{
    if (s >= fmi3Error && !lic_in_python_host() && in->errors_on_stderr < MAX_ERRORS_ON_STDERR) {
        in->errors_on_stderr++;
        fprintf(stderr, "[%s] %s%s\n", in->name, text,
                in->errors_on_stderr == MAX_ERRORS_ON_STDERR ? " (further errors of this instance: "
                                                               "only to the host's logger)" : "");
    }
    if (!in->logger) return;
    if (s < fmi3Warning && (!in->logging_on || !category_enabled(in, category))) return;
    in->logger(in->env, s, category ? category : category_of(s), text);
}

static void emitf(instance_t *in, fmi3Status s, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static void emitf(instance_t *in, fmi3Status s, const char *fmt, ...)
{
    char text[TEXT_SIZE];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    emit(in, s, NULL, text);
}

static fmi3Status refuse(instance_t *in, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static fmi3Status refuse(instance_t *in, const char *fmt, ...)
{
    char text[TEXT_SIZE];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    emit(in, fmi3Error, NULL, text);
    return fmi3Error;
}

/* the slave's log queue to the host (GIL held) */
static void drain(instance_t *in)
{
    if (!in->queue) return;
    lic_ssize_t n = P.ListSize(in->queue);
    if (n <= 0) {
        if (n < 0) P.ErrClear();
        return;
    }
    for (lic_ssize_t i = 0; i < n; i++) {
        PyObj item = P.ListGetItem(in->queue, i); /* borrowed */
        if (!item) break;
        char text[TEXT_SIZE], category[128];
        long status = 0;
        PyObj v = P.ObjectGetAttrString(item, "status");
        if (v) {
            status = P.LongAsLong(v);
            P.DecRef(v);
        }
        P.ErrClear();
        v = P.ObjectGetAttrString(item, "category");
        category[0] = '\0';
        if (v && v != P.None) lic_copy_text(v, category, sizeof category);
        if (v) P.DecRef(v);
        P.ErrClear();
        v = P.ObjectGetAttrString(item, "msg");
        text[0] = '\0';
        if (v) {
            PyObj s = P.ObjectGetAttrString(v, "__str__");
            PyObj args = s ? P.TupleNew(0) : NULL;
            PyObj str = args ? P.ObjectCall(s, args, NULL) : NULL;
            lic_copy_text(str, text, sizeof text);
            if (str) P.DecRef(str);
            if (args) P.DecRef(args);
            if (s) P.DecRef(s);
            P.DecRef(v);
        }
        P.ErrClear();
        if (status < fmi3OK || status > fmi3Fatal) status = fmi3OK;
        if (status == fmi3Fatal) status = fmi3Error; /* the instance goes on: not fatal */
        emit(in, (fmi3Status)status, category[0] ? category : NULL, text);
    }
    if (P.ListSetSlice(in->queue, 0, n, NULL) != 0) P.ErrClear();
}

static fmi3Status python_error(instance_t *in, const char *function)
{
    char text[TEXT_SIZE];
    lic_describe_exception(text, sizeof text, in->logging_on);
    drain(in);
    return refuse(in, "%s: %s", function, text);
}

static void clear_cache(instance_t *in)
{
    for (int k = 0; k < VR_CACHE; k++) {
        vr_entry_t *e = &in->cache[k];
        if (e->tuple) P.DecRef(e->tuple);
        if (e->args) P.DecRef(e->args);
        free(e->vrs);
        memset(e, 0, sizeof *e);
    }
}

static void free_table(var_t *vars, size_t n)
{
    for (size_t i = 0; vars && i < n; i++) free(vars[i].name);
    free(vars);
}

static void drop_slave(instance_t *in)
{
    for (int k = 0; k < NMETHODS; k++) {
        if (in->method[k]) P.DecRef(in->method[k]);
        in->method[k] = NULL;
    }
    clear_cache(in);
    if (in->queue) P.DecRef(in->queue);
    if (in->slave) P.DecRef(in->slave);
    if (in->strings) P.DecRef(in->strings);
    in->queue = in->slave = in->strings = NULL;
}

/* GIL held: the variable table of `slave` (bridge.variables3); 0 on success, else -1 with
 * the exception pending */
static int read_table(PyObj slave, var_t **out, size_t *nout)
{
    PyObj f = lic_bridge("variables3");
    PyObj args = f ? P.TupleNew(1) : NULL;
    if (!args) return -1;
    P.IncRef(slave);
    P.TupleSetItem(args, 0, slave);
    PyObj table = P.ObjectCall(f, args, NULL);
    P.DecRef(args);
    if (!table) return -1;
    var_t *vars = NULL;
    size_t nvars = 0;
    lic_ssize_t n = P.ListSize(table);
    if (n < 0) goto fail;
    unsigned long max_vr = 0;
    for (lic_ssize_t i = 0; i < n; i++) {
        unsigned long vr = (unsigned long)P.LongAsLong(P.TupleGetItem(P.ListGetItem(table, i), 0));
        if (P.ErrOccurred()) goto fail;
        if (vr > max_vr) max_vr = vr;
    }
    nvars = n ? (size_t)max_vr + 1 : 0;
    if (nvars > MAX_VARIABLES) nvars = MAX_VARIABLES;
    vars = calloc(nvars ? nvars : 1, sizeof *vars);
    if (!vars) goto fail;
    for (lic_ssize_t i = 0; i < n; i++) {
        PyObj row = P.ListGetItem(table, i);
        unsigned long vr = (unsigned long)P.LongAsLong(P.TupleGetItem(row, 0));
        if (vr >= nvars) continue;
        var_t *v = &vars[vr];
        v->type = (signed char)P.LongAsLong(P.TupleGetItem(row, 1));
        v->causality = (signed char)P.LongAsLong(P.TupleGetItem(row, 2));
        v->variability = (signed char)P.LongAsLong(P.TupleGetItem(row, 3));
        char name[512];
        lic_copy_text(P.TupleGetItem(row, 4), name, sizeof name);
        v->settable = (signed char)P.ObjectIsTrue(P.TupleGetItem(row, 5));
        long size = P.LongAsLong(P.TupleGetItem(row, 6));
        if (P.ErrOccurred()) goto fail;
        v->size = size < 0 ? 0 : (size_t)size;
        free(v->name);
        v->name = strdup(name);
        v->present = v->type >= 0 && v->type < NTYPES;
    }
    P.DecRef(table);
    *out = vars;
    *nout = nvars;
    return 0;
fail:
    P.DecRef(table);
    free_table(vars, nvars);
    return -1;
}

/* GIL held: read the variable table again (array sizes follow the structural parameters) */
static int refresh_table(instance_t *in)
{
    var_t *vars = NULL;
    size_t nvars = 0;
    if (read_table(in->slave, &vars, &nvars) != 0) return -1;
    free_table(in->vars, in->nvars);
    in->vars = vars;
    in->nvars = nvars;
    return 0;
}

/* GIL held: make `slave` (a new reference) the instance's slave. 0 on success; on failure
 * the exception is pending and nothing changed. */
static int adopt_slave(instance_t *in, PyObj slave)
{
    PyObj method[NMETHODS] = {0}, queue = NULL;
    var_t *vars = NULL;
    size_t nvars = 0;
    for (int k = 0; k < NMETHODS; k++)
        if (!(method[k] = P.ObjectGetAttrString(slave, METHOD[k]))) goto fail;
    if (!(queue = lic_call_method(slave, "_get_log_queue", NULL))) goto fail;
    if (read_table(slave, &vars, &nvars) != 0) goto fail;
    drop_slave(in);
    free_table(in->vars, in->nvars);
    for (int k = 0; k < NMETHODS; k++) in->method[k] = method[k];
    in->queue = queue;
    in->slave = slave;
    in->vars = vars;
    in->nvars = nvars;
    return 0;
fail:
    for (int k = 0; k < NMETHODS; k++)
        if (method[k]) P.DecRef(method[k]);
    if (queue) P.DecRef(queue);
    return -1;
}

/* ---------------------------------------------------------------------------------- */
/* value references                                                                   */

static const char *cannot_set(const instance_t *in, const var_t *v)
{
    if (in->mode == M_TERMINATED) return "the instance is terminated (call fmi3Reset first)";
    if (v->causality == C_OUTPUT) return "it is an output, computed by the FMU";
    if (v->causality == C_CALCULATED || v->causality == C_LOCAL)
        return "it is computed by the FMU (calculated parameter or local variable)";
    if (v->causality == C_INDEPENDENT) return "it is the independent variable (time), set by fmi3DoStep";
    if (v->variability == V_CONSTANT) return "it is a constant";
    if (!v->settable) return "it has no setter in the slave";
    if (v->causality == C_STRUCTURAL && in->mode != M_CONFIGURATION)
        return "it is a structural parameter: set it in Configuration Mode (fmi3EnterConfigurationMode after "
               "fmi3InstantiateCoSimulation or fmi3Reset, then fmi3ExitConfigurationMode)";
    if (v->causality != C_STRUCTURAL && in->mode == M_CONFIGURATION)
        return "only structural parameters can be set in Configuration Mode (call fmi3ExitConfigurationMode "
               "first)";
    if (v->causality == C_PARAMETER && v->variability == V_FIXED && in->mode == M_STEP)
        return "it is a fixed parameter: set it before fmi3ExitInitializationMode (after "
               "fmi3InstantiateCoSimulation or fmi3Reset)";
    return NULL;
}

/* every value reference known and of `type`, nValues their size; for a set also settable
 * now. 0 if all are, else -1 (refused with a message). */
static int check_references(instance_t *in, const char *function, const fmi3ValueReference vr[], size_t n,
                            size_t nvalues, int type, int setting, int *structural)
{
    size_t total = 0;
    *structural = 0;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= in->nvars || !in->vars[vr[i]].present) {
            refuse(in, "%s: unknown value reference %u (this FMU's are 0 to %zu); nothing was %s", function,
                   vr[i], in->nvars ? in->nvars - 1 : 0, setting ? "set" : "read");
            return -1;
        }
        const var_t *v = &in->vars[vr[i]];
        if (v->type != type) {
            refuse(in, "%s: value reference %u is %s, of type %s; nothing was %s", function, vr[i], v->name,
                   TYPE_NAME[(int)v->type], setting ? "set" : "read");
            return -1;
        }
        const char *why = setting ? cannot_set(in, v) : NULL;
        if (why) {
            refuse(in, "%s: %s cannot be set: %s; nothing was set", function, v->name, why);
            return -1;
        }
        if (v->causality == C_STRUCTURAL) *structural = 1;
        total += v->size;
    }
    if (total != nvalues) {
        char names[1024];
        size_t used = 0;
        names[0] = '\0';
        for (size_t i = 0; i < n && used + 64 < sizeof names; i++) {
            const var_t *v = &in->vars[vr[i]];
            used += (size_t)snprintf(names + used, sizeof names - used, "%s%s (%zu)", i ? ", " : "", v->name,
                                     v->size);
        }
        refuse(in, "%s: nValues = %zu, but the variables have %zu values: %s; nothing was %s", function,
               nvalues, total, names, setting ? "set" : "read");
        return -1;
    }
    return 0;
}

static vr_entry_t *references(instance_t *in, const fmi3ValueReference vr[], size_t n)
{
    for (int k = 0; k < VR_CACHE; k++) {
        vr_entry_t *e = &in->cache[k];
        if (e->args && e->n == n && memcmp(e->vrs, vr, n * sizeof *vr) == 0) return e;
    }
    vr_entry_t *e = &in->cache[in->cache_next];
    in->cache_next = (in->cache_next + 1) % VR_CACHE;
    if (e->tuple) P.DecRef(e->tuple);
    if (e->args) P.DecRef(e->args);
    free(e->vrs);
    memset(e, 0, sizeof *e);
    PyObj tuple = P.TupleNew((lic_ssize_t)n);
    PyObj args = P.TupleNew(1);
    fmi3ValueReference *copy = malloc(n ? n * sizeof *vr : 1);
    if (!tuple || !args || !copy) goto fail;
    for (size_t i = 0; i < n; i++) {
        PyObj v = P.LongFromUnsignedLong(vr[i]);
        if (!v || P.TupleSetItem(tuple, (lic_ssize_t)i, v) != 0) goto fail;
    }
    memcpy(copy, vr, n * sizeof *vr);
    P.IncRef(tuple);
    P.TupleSetItem(args, 0, tuple);
    e->n = n;
    e->vrs = copy;
    e->tuple = tuple;
    e->args = args;
    return e;
fail:
    if (tuple) P.DecRef(tuple);
    if (args) P.DecRef(args);
    free(copy);
    return NULL;
}

/* ---------------------------------------------------------------------------------- */
/* get and set                                                                        */

static size_t type_size(int type)
{
    switch (type) {
    case T_FLOAT64: return sizeof(fmi3Float64);
    case T_INT32: return sizeof(fmi3Int32);
    case T_UINT64: return sizeof(fmi3UInt64);
    case T_BOOLEAN: return sizeof(fmi3Boolean);
    case T_STRING: return sizeof(fmi3String);
    case T_FLOAT32: return sizeof(fmi3Float32);
    case T_INT8: case T_UINT8: return 1;
    case T_INT16: case T_UINT16: return 2;
    case T_UINT32: return 4;
    case T_INT64: return 8;
    case T_BINARY: return sizeof(fmi3Binary);
    default: return sizeof(fmi3Clock);
    }
}

static void zero_fill(int type, void *values, size_t n)
{
    if (!values) return;
    if (type == T_STRING) {
        for (size_t i = 0; i < n; i++) ((fmi3String *)values)[i] = "";
    } else if (type == T_BINARY) {
        for (size_t i = 0; i < n; i++) ((fmi3Binary *)values)[i] = NULL;
    } else {
        memset(values, 0, n * type_size(type));
    }
}

/* an integer item of a result (an int, or an object with an integer `value`: pythonfmu3's
 * get_uint64 gives ctypes.c_uint64) */
static int item_integer(PyObj item, long *out)
{
    long x = P.LongAsLong(item);
    if (x == -1 && P.ErrOccurred()) {
        P.ErrClear();
        PyObj value = P.ObjectGetAttrString(item, "value");
        if (!value) return -1;
        x = P.LongAsLong(value);
        P.DecRef(value);
        if (x == -1 && P.ErrOccurred()) return -1;
    }
    *out = x;
    return 0;
}

/* GIL held */
static fmi3Status get_values(instance_t *in, const char *function, int type, const fmi3ValueReference vr[],
                             size_t n, void *values, size_t nvalues)
{
    vr_entry_t *e = references(in, vr, n);
    if (!e) return python_error(in, function);
    PyObj result = P.ObjectCall(in->method[GET_FLOAT64 + type], e->args, NULL);
    if (!result) return python_error(in, function);
    fmi3Status status = fmi3OK;
    lic_ssize_t got = P.ListSize(result);
    int is_list = got >= 0;
    if (!is_list) {
        P.ErrClear();
        got = P.SequenceSize(result);
    }
    if (got != (lic_ssize_t)nvalues) {
        if (got < 0) P.ErrClear();
        P.DecRef(result);
        drain(in);
        return refuse(in, "%s: the slave's %s returned %zd values for %zu", function, METHOD[GET_FLOAT64 + type],
                      got, nvalues);
    }
    PyObj strings = NULL;
    if (type == T_STRING && !(strings = P.ListNew(0))) {
        P.DecRef(result);
        return python_error(in, function);
    }
    for (size_t i = 0; i < nvalues && status == fmi3OK; i++) {
        PyObj item = is_list ? P.ListGetItem(result, (lic_ssize_t)i) : P.SequenceGetItem(result, (lic_ssize_t)i);
        if (!item) {
            status = python_error(in, function);
            break;
        }
        switch (type) {
        case T_FLOAT64: {
            double x = P.FloatAsDouble(item);
            if (x == -1.0 && P.ErrOccurred()) status = python_error(in, function);
            else ((fmi3Float64 *)values)[i] = x;
            break;
        }
        case T_INT32: {
            long x = 0;
            if (item_integer(item, &x) != 0) status = python_error(in, function);
            else if (x < INT32_MIN || x > INT32_MAX)
                status = refuse(in, "%s: value %zu = %ld does not fit an fmi3Int32", function, i, x);
            else ((fmi3Int32 *)values)[i] = (fmi3Int32)x;
            break;
        }
        case T_UINT64: {
            long x = 0;
            if (item_integer(item, &x) != 0) status = python_error(in, function);
            else if (x < 0) status = refuse(in, "%s: value %zu = %ld does not fit an fmi3UInt64", function, i, x);
            else ((fmi3UInt64 *)values)[i] = (fmi3UInt64)x;
            break;
        }
        case T_BOOLEAN: {
            int x = P.ObjectIsTrue(item);
            if (x < 0) status = python_error(in, function);
            else ((fmi3Boolean *)values)[i] = x ? fmi3True : fmi3False;
            break;
        }
        default: {
            PyObj bytes = P.UnicodeAsEncodedString(item, "utf-8", "surrogateescape");
            if (!bytes || P.ListAppend(strings, bytes) != 0) status = python_error(in, function);
            else ((fmi3String *)values)[i] = P.BytesAsString(bytes);
            if (bytes) P.DecRef(bytes);
            break;
        }
        }
        if (!is_list) P.DecRef(item);
    }
    P.DecRef(result);
    if (type == T_STRING) {
        if (status == fmi3OK) {
            if (in->strings) P.DecRef(in->strings);
            in->strings = strings;
        } else {
            P.DecRef(strings);
        }
    }
    drain(in);
    if (status != fmi3OK) zero_fill(type, values, nvalues);
    return status;
}

/* GIL held */
static fmi3Status set_values(instance_t *in, const char *function, int type, const fmi3ValueReference vr[],
                             size_t n, const void *values, size_t nvalues)
{
    vr_entry_t *e = references(in, vr, n);
    if (!e) return python_error(in, function);
    PyObj list = P.ListNew((lic_ssize_t)nvalues);
    if (!list) return python_error(in, function);
    for (size_t i = 0; i < nvalues; i++) {
        PyObj item = NULL;
        switch (type) {
        case T_FLOAT64: item = P.FloatFromDouble(((const fmi3Float64 *)values)[i]); break;
        case T_INT32: item = P.LongFromLong(((const fmi3Int32 *)values)[i]); break;
        case T_UINT64: item = P.LongFromUnsignedLong((unsigned long)((const fmi3UInt64 *)values)[i]); break;
        case T_BOOLEAN: item = P.BoolFromLong(((const fmi3Boolean *)values)[i] ? 1 : 0); break;
        default: {
            const char *s = ((const fmi3String *)values)[i];
            if (!s) {
                P.DecRef(list);
                return refuse(in, "%s: string value %zu is a NULL pointer; nothing was set", function, i);
            }
            item = P.UnicodeDecodeUTF8(s, (lic_ssize_t)strlen(s), "strict");
            if (!item) {
                P.ErrClear();
                P.DecRef(list);
                return refuse(in, "%s: string value %zu is not valid UTF-8 text; nothing was set", function, i);
            }
        }
        }
        if (!item || P.ListSetItem(list, (lic_ssize_t)i, item) != 0) {
            P.DecRef(list);
            return python_error(in, function);
        }
    }
    PyObj args = P.TupleNew(2);
    if (!args) {
        P.DecRef(list);
        return python_error(in, function);
    }
    P.IncRef(e->tuple);
    P.TupleSetItem(args, 0, e->tuple);
    P.TupleSetItem(args, 1, list);
    PyObj result = P.ObjectCall(in->method[SET_FLOAT64 + type], args, NULL);
    P.DecRef(args);
    if (!result) return python_error(in, function);
    int status = lic_result_status(result, fmi3OK);
    P.DecRef(result);
    drain(in);
    return (fmi3Status)status;
}

static fmi3Status get_common(fmi3Instance c, const char *function, int type, const fmi3ValueReference vr[],
                             size_t n, void *values, size_t nvalues)
{
    instance_t *in = lookup(c);
    if (!in) {
        zero_fill(type, values, nvalues);
        return fmi3Error;
    }
    if (n == 0 && nvalues == 0) return fmi3OK;
    if ((n && !vr) || (nvalues && !values))
        return refuse(in, "%s: NULL array for %zu value references and %zu values", function, n, nvalues);
    int structural = 0;
    if (check_references(in, function, vr, n, nvalues, type, 0, &structural) != 0) {
        zero_fill(type, values, nvalues);
        return fmi3Error;
    }
    if (type >= SERVED) return refuse(in, "%s: not supported by this FMU's native layer", function);
    lic_gil_t gil = lic_gil_enter();
    fmi3Status s = get_values(in, function, type, vr, n, values, nvalues);
    lic_gil_leave(gil);
    return s;
}

static fmi3Status set_common(fmi3Instance c, const char *function, int type, const fmi3ValueReference vr[],
                             size_t n, const void *values, size_t nvalues)
{
    instance_t *in = lookup(c);
    if (!in) return fmi3Error;
    if (n == 0 && nvalues == 0) return fmi3OK;
    if ((n && !vr) || (nvalues && !values))
        return refuse(in, "%s: NULL array for %zu value references and %zu values; nothing was set", function, n,
                      nvalues);
    int structural = 0;
    if (check_references(in, function, vr, n, nvalues, type, 1, &structural) != 0) return fmi3Error;
    if (type >= SERVED) return refuse(in, "%s: not supported by this FMU's native layer", function);
    lic_gil_t gil = lic_gil_enter();
    fmi3Status s = set_values(in, function, type, vr, n, values, nvalues);
    if (structural && refresh_table(in) != 0) s = python_error(in, function);
    lic_gil_leave(gil);
    return s;
}

#define GETTER(T, CT, CODE)                                                                                 \
    EXPORT fmi3Status fmi3Get##T(fmi3Instance c, const fmi3ValueReference vr[], size_t n, CT values[],     \
                                 size_t nValues)                                                           \
    {                                                                                                       \
        return get_common(c, "fmi3Get" #T, CODE, vr, n, values, nValues);                                  \
    }
#define SETTER(T, CT, CODE)                                                                                 \
    EXPORT fmi3Status fmi3Set##T(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const CT values[], \
                                 size_t nValues)                                                           \
    {                                                                                                       \
        return set_common(c, "fmi3Set" #T, CODE, vr, n, values, nValues);                                  \
    }

GETTER(Float32, fmi3Float32, T_FLOAT32)
GETTER(Float64, fmi3Float64, T_FLOAT64)
GETTER(Int8, fmi3Int8, T_INT8)
GETTER(UInt8, fmi3UInt8, T_UINT8)
GETTER(Int16, fmi3Int16, T_INT16)
GETTER(UInt16, fmi3UInt16, T_UINT16)
GETTER(Int32, fmi3Int32, T_INT32)
GETTER(UInt32, fmi3UInt32, T_UINT32)
GETTER(Int64, fmi3Int64, T_INT64)
GETTER(UInt64, fmi3UInt64, T_UINT64)
GETTER(Boolean, fmi3Boolean, T_BOOLEAN)
GETTER(String, fmi3String, T_STRING)
SETTER(Float32, fmi3Float32, T_FLOAT32)
SETTER(Float64, fmi3Float64, T_FLOAT64)
SETTER(Int8, fmi3Int8, T_INT8)
SETTER(UInt8, fmi3UInt8, T_UINT8)
SETTER(Int16, fmi3Int16, T_INT16)
SETTER(UInt16, fmi3UInt16, T_UINT16)
SETTER(Int32, fmi3Int32, T_INT32)
SETTER(UInt32, fmi3UInt32, T_UINT32)
SETTER(Int64, fmi3Int64, T_INT64)
SETTER(UInt64, fmi3UInt64, T_UINT64)
SETTER(Boolean, fmi3Boolean, T_BOOLEAN)
SETTER(String, fmi3String, T_STRING)

EXPORT fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t n, size_t valueSizes[],
                                fmi3Binary values[], size_t nValues)
{
    for (size_t i = 0; valueSizes && i < nValues; i++) valueSizes[i] = 0;
    return get_common(c, "fmi3GetBinary", T_BINARY, vr, n, values, nValues);
}

EXPORT fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const size_t valueSizes[],
                                const fmi3Binary values[], size_t nValues)
{
    (void)valueSizes;
    return set_common(c, "fmi3SetBinary", T_BINARY, vr, n, values, nValues);
}

EXPORT fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Clock values[])
{
    return get_common(c, "fmi3GetClock", T_CLOCK, vr, n, values, n);
}

EXPORT fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Clock values[])
{
    return set_common(c, "fmi3SetClock", T_CLOCK, vr, n, values, n);
}

/* ---------------------------------------------------------------------------------- */
/* life cycle                                                                         */

EXPORT const char *fmi3GetVersion(void) { return fmi3Version; }

static void log_plain(fmi3LogMessageCallback logger, fmi3InstanceEnvironment env, const char *name,
                      const char *text)
{
    if (logger) logger(env, fmi3Error, "logStatusError", text);
    fprintf(stderr, "[%s] fmi3InstantiateCoSimulation failed: %s\n", name ? name : "", text);
}

static PyObj slave_class(const char *resources)
{
    if (g_class && strcmp(g_class_resources, resources) == 0) return g_class;
    PyObj find = lic_bridge("slave_class");
    PyObj args = find ? P.TupleNew(2) : NULL;
    PyObj path = args ? P.UnicodeDecodeFSDefault(resources) : NULL;
    if (!path) {
        if (args) P.DecRef(args);
        return NULL;
    }
    P.TupleSetItem(args, 0, path);
    P.TupleSetItem(args, 1, P.UnicodeFromString("Fmi3SlaveBase"));
    PyObj cls = P.ErrOccurred() ? NULL : P.ObjectCall(find, args, NULL);
    P.DecRef(args);
    if (!cls) return NULL;
    if (g_class) P.DecRef(g_class);
    g_class = cls;
    snprintf(g_class_resources, sizeof g_class_resources, "%s", resources);
    return g_class;
}

static void free_instance(instance_t *in)
{
    for (size_t i = 0; i < in->ncategories; i++) free(in->categories[i]);
    free(in->categories);
    free(in->name);
    in->magic = 0;
    free(in);
}

static PyObj new_slave(instance_t *in, const char *function)
{
    PyObj f = lic_bridge(function);
    PyObj args = f ? P.TupleNew(function[0] == 'i' ? 5 : 4) : NULL;
    if (!args) return NULL;
    P.IncRef(in->cls);
    P.TupleSetItem(args, 0, in->cls);
    P.TupleSetItem(args, 1, P.UnicodeDecodeUTF8(in->name, (lic_ssize_t)strlen(in->name), "surrogateescape"));
    P.TupleSetItem(args, 2, P.UnicodeDecodeFSDefault(in->resources));
    P.TupleSetItem(args, 3, P.BoolFromLong(in->visible));
    if (function[0] == 'i') {
        P.IncRef(in->token);
        P.TupleSetItem(args, 4, in->token);
    }
    PyObj slave = P.ErrOccurred() ? NULL : P.ObjectCall(f, args, NULL);
    P.DecRef(args);
    return slave;
}

static int is_directory(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0 && S_ISDIR(st.st_mode);
}

/* the resources folder: FMI 3 passes a path (with a trailing separator); a host that passes
 * a file: URI (FMI 2's form) gets it decoded; without either, <binary>/../../resources */
static void resources_folder(const char *path, char *out, size_t size)
{
    if (path && path[0]) {
        snprintf(out, size, "%s", path);
        size_t n = strlen(out);
        while (n > 1 && out[n - 1] == '/') out[--n] = '\0';
        if (is_directory(out)) return;
        if (strncmp(path, "file:", 5) == 0) {
            lic_resources_dir(path, out, size);
            return;
        }
    }
    lic_resources_dir(NULL, out, size);
}

static void release_token(instance_t *in)
{
    PyObj release = lic_bridge("release");
    PyObj args = release && in->token ? P.TupleNew(1) : NULL;
    if (args) {
        P.IncRef(in->token);
        P.TupleSetItem(args, 0, in->token);
        PyObj r = P.ObjectCall(release, args, NULL);
        if (r) P.DecRef(r);
        P.DecRef(args);
    }
    P.ErrClear();
}

EXPORT fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                                fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                                fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                                const fmi3ValueReference requiredIntermediateVariables[],
                                                size_t nRequiredIntermediateVariables,
                                                fmi3InstanceEnvironment instanceEnvironment,
                                                fmi3LogMessageCallback logMessage,
                                                fmi3IntermediateUpdateCallback intermediateUpdate)
{
    /* no event mode, no early return, no intermediate update (the modelDescription says so):
     * the host's offers are not needed */
    (void)instantiationToken, (void)eventModeUsed, (void)earlyReturnAllowed, (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables, (void)intermediateUpdate;
    char text[TEXT_SIZE];
    if (!instanceName || !instanceName[0]) {
        log_plain(logMessage, instanceEnvironment, "", "instanceName is NULL or empty; give the instance a name");
        return NULL;
    }
    char resources[PATH_MAX];
    resources_folder(resourcePath, resources, sizeof resources);
    const char *info = NULL;
    if (lic_python_ready(resources, &info) != 0) {
        log_plain(logMessage, instanceEnvironment, instanceName, lic_python_report());
        return NULL;
    }
    instance_t *in = calloc(1, sizeof *in);
    if (!in || !(in->name = strdup(instanceName))) {
        free(in);
        log_plain(logMessage, instanceEnvironment, instanceName, "out of memory");
        return NULL;
    }
    in->magic = INSTANCE_MAGIC;
    in->logger = logMessage;
    in->env = instanceEnvironment;
    in->logging_on = loggingOn ? 1 : 0;
    in->visible = visible ? 1 : 0;
    in->mode = M_INSTANTIATED;
    snprintf(in->resources, sizeof in->resources, "%s", resources);

    lic_gil_t gil = lic_gil_enter();
    PyObj slave = NULL;
    PyObj cls = slave_class(resources);
    if (cls) {
        P.IncRef(cls);
        in->cls = cls;
        in->token = P.LongFromUnsignedLong((unsigned long)(uintptr_t)in);
        if (in->token && (slave = new_slave(in, "instantiate")) && adopt_slave(in, slave) != 0) {
            P.DecRef(slave);
            slave = NULL;
        }
    }
    if (!slave) {
        lic_describe_exception(text, sizeof text, in->logging_on);
        release_token(in);
        if (in->cls) P.DecRef(in->cls);
        if (in->token) P.DecRef(in->token);
        lic_gil_leave(gil);
        log_plain(logMessage, instanceEnvironment, instanceName, text);
        free_instance(in);
        return NULL;
    }
    drain(in);
    lic_gil_leave(gil);
    if (in->logging_on && info && info[0]) emitf(in, fmi3OK, "native FMI 3 layer of fmu_loader, in %s", info);
    pthread_mutex_lock(&g_lock);
    in->next = g_instances;
    g_instances = in;
    pthread_mutex_unlock(&g_lock);
    return in;
}

EXPORT fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                                 fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                                 fmi3InstanceEnvironment instanceEnvironment,
                                                 fmi3LogMessageCallback logMessage)
{
    (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    log_plain(logMessage, instanceEnvironment, instanceName,
              "this FMU supports co-simulation only (fmi3InstantiateCoSimulation), not model exchange");
    return NULL;
}

EXPORT fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                                      fmi3String resourcePath, fmi3Boolean visible,
                                                      fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                                      fmi3LogMessageCallback logMessage,
                                                      fmi3ClockUpdateCallback clockUpdate,
                                                      fmi3LockPreemptionCallback lockPreemption,
                                                      fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn, (void)clockUpdate;
    (void)lockPreemption, (void)unlockPreemption;
    log_plain(logMessage, instanceEnvironment, instanceName,
              "this FMU supports co-simulation only (fmi3InstantiateCoSimulation), not scheduled execution");
    return NULL;
}

static void free_states_of(instance_t *in);

EXPORT void fmi3FreeInstance(fmi3Instance c)
{
    pthread_mutex_lock(&g_lock);
    instance_t **link = &g_instances;
    while (*link && (void *)*link != c) link = &(*link)->next;
    instance_t *in = *link;
    if (in) *link = in->next;
    pthread_mutex_unlock(&g_lock);
    if (!in || in->magic != INSTANCE_MAGIC) return;
    free_states_of(in);
    lic_gil_t gil = lic_gil_enter();
    if (in->mode == M_INIT || in->mode == M_STEP) { /* free without terminate: release what it holds */
        PyObj r = lic_call_method(in->slave, "terminate", NULL);
        if (r) P.DecRef(r);
        else python_error(in, "fmi3FreeInstance (terminate)");
        drain(in);
    }
    release_token(in);
    drop_slave(in);
    free_table(in->vars, in->nvars);
    in->vars = NULL;
    in->nvars = 0;
    if (in->cls) P.DecRef(in->cls);
    if (in->token) P.DecRef(in->token);
    lic_gil_leave(gil);
    free_instance(in);
}

EXPORT fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean loggingOn, size_t n, const fmi3String categories[])
{
    instance_t *in = lookup(c);
    if (!in) return fmi3Error;
    if (n > 0 && !categories) return refuse(in, "fmi3SetDebugLogging: NULL array for %zu categories", n);
    for (size_t i = 0; i < n; i++)
        if (!categories[i]) return refuse(in, "fmi3SetDebugLogging: category %zu is a NULL pointer", i);
    char **copy = n ? calloc(n, sizeof *copy) : NULL;
    if (n && !copy) return refuse(in, "fmi3SetDebugLogging: out of memory");
    for (size_t i = 0; i < n; i++) copy[i] = strdup(categories[i]);
    for (size_t i = 0; i < in->ncategories; i++) free(in->categories[i]);
    free(in->categories);
    in->categories = copy;
    in->ncategories = n;
    in->logging_on = loggingOn ? 1 : 0;
    return fmi3OK;
}

static fmi3Status call_slave(instance_t *in, const char *function, const char *method, PyObj args, int if_false)
{
    PyObj result = lic_call_method(in->slave, method, args);
    if (!result) return python_error(in, function);
    int status = lic_result_status(result, if_false);
    P.DecRef(result);
    drain(in);
    return (fmi3Status)status;
}

EXPORT fmi3Status fmi3EnterConfigurationMode(fmi3Instance c)
{
    instance_t *in = lookup(c);
    if (!in) return fmi3Error;
    if (in->mode == M_STEP)
        return refuse(in, "fmi3EnterConfigurationMode: this FMU has no tunable structural parameters, so there is "
                      "no Reconfiguration Mode; call fmi3Reset, then fmi3EnterConfigurationMode");
    if (in->mode != M_INSTANTIATED)
        return refuse(in, "fmi3EnterConfigurationMode: only allowed after fmi3InstantiateCoSimulation or fmi3Reset; "
                      "%s", MODE_TEXT[in->mode]);
    in->mode = M_CONFIGURATION;
    return fmi3OK;
}

EXPORT fmi3Status fmi3ExitConfigurationMode(fmi3Instance c)
{
    instance_t *in = lookup(c);
    if (!in) return fmi3Error;
    if (in->mode != M_CONFIGURATION)
        return refuse(in, "fmi3ExitConfigurationMode: only allowed in Configuration Mode; %s", MODE_TEXT[in->mode]);
    in->mode = M_INSTANTIATED;
    return fmi3OK;
}

EXPORT fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                              fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    instance_t *in = lookup(c);
    if (!in) return fmi3Error;
    if (in->mode != M_INSTANTIATED)
        return refuse(in, "fmi3EnterInitializationMode: only allowed after fmi3InstantiateCoSimulation or fmi3Reset "
                      "(and fmi3ExitConfigurationMode); %s", MODE_TEXT[in->mode]);
    if (!isfinite(startTime) || (stopTimeDefined && !isfinite(stopTime)) || (toleranceDefined && !isfinite(tolerance)))
        return refuse(in, "fmi3EnterInitializationMode: startTime = %g, stopTime = %g, tolerance = %g must be finite "
                      "numbers", startTime, stopTime, tolerance);
    lic_gil_t gil = lic_gil_enter();
    PyObj args = P.TupleNew(1);
    fmi3Status s;
    if (args) {
        P.TupleSetItem(args, 0, P.FloatFromDouble(startTime));
        s = call_slave(in, "fmi3EnterInitializationMode", "setup_experiment", args, fmi3OK);
        P.DecRef(args);
    } else {
        s = python_error(in, "fmi3EnterInitializationMode");
    }
    if (s <= fmi3Warning) {
        fmi3Status e = call_slave(in, "fmi3EnterInitializationMode", "enter_initialization_mode", NULL, fmi3OK);
        if (e > s) s = e;
    }
    lic_gil_leave(gil);
    if (s <= fmi3Warning) in->mode = M_INIT;
    return s;
}

EXPORT fmi3Status fmi3ExitInitializationMode(fmi3Instance c)
{
    instance_t *in = lookup(c);
    if (!in) return fmi3Error;
    if (in->mode != M_INIT)
        return refuse(in, "fmi3ExitInitializationMode: only allowed in Initialization Mode; %s", MODE_TEXT[in->mode]);
    lic_gil_t gil = lic_gil_enter();
    fmi3Status s = call_slave(in, "fmi3ExitInitializationMode", "exit_initialization_mode", NULL, fmi3OK);
    lic_gil_leave(gil);
    in->mode = M_STEP; /* even after an error: the slave answers every doStep with the reason */
    return s;
}

EXPORT fmi3Status fmi3EnterEventMode(fmi3Instance c)
{
    instance_t *in = lookup(c);
    if (!in) return fmi3Error;
    return refuse(in, "fmi3EnterEventMode: not supported (hasEventMode is false)");
}

EXPORT fmi3Status fmi3EnterStepMode(fmi3Instance c)
{
    instance_t *in = lookup(c);
    if (!in) return fmi3Error;
    return refuse(in, "fmi3EnterStepMode: only used with event mode, which this FMU has not (hasEventMode is false): "
                  "fmi3ExitInitializationMode enters Step Mode");
}

EXPORT fmi3Status fmi3Terminate(fmi3Instance c)
{
    instance_t *in = lookup(c);
    if (!in) return fmi3Error;
    if (in->mode == M_TERMINATED) return fmi3OK;
    if (in->mode != M_STEP)
        return refuse(in, "fmi3Terminate: only allowed after initialisation; %s", MODE_TEXT[in->mode]);
    lic_gil_t gil = lic_gil_enter();
    fmi3Status s = call_slave(in, "fmi3Terminate", "terminate", NULL, fmi3OK);
    lic_gil_leave(gil);
    in->mode = M_TERMINATED;
    return s;
}

EXPORT fmi3Status fmi3Reset(fmi3Instance c)
{
    instance_t *in = lookup(c);
    if (!in) return fmi3Error;
    lic_gil_t gil = lic_gil_enter();
    fmi3Status s = fmi3OK;
    PyObj slave = new_slave(in, "construct"); /* pythonfmu3's reset: a new slave object */
    if (!slave || adopt_slave(in, slave) != 0) {
        if (slave) P.DecRef(slave);
        s = python_error(in, "fmi3Reset");
    } else {
        drain(in);
        in->mode = M_INSTANTIATED;
    }
    lic_gil_leave(gil);
    return s;
}

EXPORT fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                             fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                             fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = t;
    instance_t *in = lookup(c);
    if (!in) return fmi3Error;
    if (in->mode != M_STEP) return refuse(in, "fmi3DoStep: %s", MODE_TEXT[in->mode]);
    if (!isfinite(t) || !isfinite(h))
        return refuse(in, "fmi3DoStep: currentCommunicationPoint = %g and communicationStepSize = %g must be "
                      "finite numbers", t, h);
    if (!(h > 0.0)) return refuse(in, "fmi3DoStep: communicationStepSize = %.17g must be > 0", h);
    lic_gil_t gil = lic_gil_enter();
    fmi3Status s;
    PyObj args = P.TupleNew(2);
    PyObj pt = args ? P.FloatFromDouble(t) : NULL, ph = pt ? P.FloatFromDouble(h) : NULL;
    if (ph) {
        P.TupleSetItem(args, 0, pt);
        P.TupleSetItem(args, 1, ph);
        PyObj result = P.ObjectCall(in->method[DO_STEP], args, NULL);
        if (result) {
            s = (fmi3Status)lic_result_status(result, fmi3Discard);
            P.DecRef(result);
            drain(in);
        } else {
            s = python_error(in, "fmi3DoStep");
        }
    } else {
        if (pt) P.DecRef(pt);
        s = python_error(in, "fmi3DoStep");
    }
    if (args) P.DecRef(args);
    lic_gil_leave(gil);
    if (s <= fmi3Warning) {
        if (lastSuccessfulTime) *lastSuccessfulTime = t + h;
    } else if (s == fmi3Discard) {
        if (terminateSimulation) *terminateSimulation = fmi3True; /* the trial was stopped */
    }
    return s;
}

/* ---------------------------------------------------------------------------------- */
/* what this FMU does not provide                                                     */

#define NOT_SUPPORTED(in, why)                                                                              \
    do {                                                                                                    \
        if (!(in)) return fmi3Error;                                                                        \
        return refuse((in), "%s: not supported (%s)", __func__, why);                                       \
    } while (0)

EXPORT fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference valueReference,
                                                      size_t *nDependencies)
{
    (void)valueReference;
    if (nDependencies) *nDependencies = 0;
    NOT_SUPPORTED(lookup(c), "the modelDescription gives the dependencies");
}

EXPORT fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference dependent,
                                              size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                              size_t elementIndicesOfIndependents[],
                                              fmi3DependencyKind dependencyKinds[], size_t nDependencies)
{
    (void)dependent, (void)elementIndicesOfDependent, (void)independents, (void)elementIndicesOfIndependents;
    (void)dependencyKinds, (void)nDependencies;
    NOT_SUPPORTED(lookup(c), "the modelDescription gives the dependencies");
}

EXPORT fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                               const fmi3ValueReference knowns[], size_t nKnowns,
                                               const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                               size_t nSensitivity)
{
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed;
    for (size_t i = 0; sensitivity && i < nSensitivity; i++) sensitivity[i] = 0.0;
    NOT_SUPPORTED(lookup(c), "providesDirectionalDerivatives is false");
}

EXPORT fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                           const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                           size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed;
    for (size_t i = 0; sensitivity && i < nSensitivity; i++) sensitivity[i] = 0.0;
    NOT_SUPPORTED(lookup(c), "providesAdjointDerivatives is false");
}

EXPORT fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                           const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues)
{
    (void)vr, (void)n, (void)orders;
    for (size_t i = 0; values && i < nValues; i++) values[i] = 0.0;
    NOT_SUPPORTED(lookup(c), "maxOutputDerivativeOrder is 0");
}

EXPORT fmi3Status fmi3GetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                         fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
{
    (void)vr, (void)n, (void)intervals, (void)qualifiers;
    NOT_SUPPORTED(lookup(c), "this FMU has no clocks");
}

EXPORT fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                          fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                          fmi3IntervalQualifier qualifiers[])
{
    (void)vr, (void)n, (void)counters, (void)resolutions, (void)qualifiers;
    NOT_SUPPORTED(lookup(c), "this FMU has no clocks");
}

EXPORT fmi3Status fmi3GetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 shifts[])
{
    (void)vr, (void)n, (void)shifts;
    NOT_SUPPORTED(lookup(c), "this FMU has no clocks");
}

EXPORT fmi3Status fmi3GetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                       fmi3UInt64 counters[], fmi3UInt64 resolutions[])
{
    (void)vr, (void)n, (void)counters, (void)resolutions;
    NOT_SUPPORTED(lookup(c), "this FMU has no clocks");
}

EXPORT fmi3Status fmi3SetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                         const fmi3Float64 intervals[])
{
    (void)vr, (void)n, (void)intervals;
    NOT_SUPPORTED(lookup(c), "this FMU has no clocks");
}

EXPORT fmi3Status fmi3SetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                          const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{
    (void)vr, (void)n, (void)counters, (void)resolutions;
    NOT_SUPPORTED(lookup(c), "this FMU has no clocks");
}

EXPORT fmi3Status fmi3SetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                      const fmi3Float64 shifts[])
{
    (void)vr, (void)n, (void)shifts;
    NOT_SUPPORTED(lookup(c), "this FMU has no clocks");
}

EXPORT fmi3Status fmi3SetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                       const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{
    (void)vr, (void)n, (void)counters, (void)resolutions;
    NOT_SUPPORTED(lookup(c), "this FMU has no clocks");
}

EXPORT fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c)
{
    NOT_SUPPORTED(lookup(c), "co-simulation without event mode");
}

EXPORT fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *discreteStatesNeedUpdate,
                                           fmi3Boolean *terminateSimulation,
                                           fmi3Boolean *nominalsOfContinuousStatesChanged,
                                           fmi3Boolean *valuesOfContinuousStatesChanged,
                                           fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime)
{
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = fmi3False;
    if (nextEventTimeDefined) *nextEventTimeDefined = fmi3False;
    if (nextEventTime) *nextEventTime = 0.0;
    NOT_SUPPORTED(lookup(c), "co-simulation without event mode");
}

EXPORT fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c)
{
    NOT_SUPPORTED(lookup(c), "co-simulation only, no model exchange");
}

EXPORT fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                              fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    if (enterEventMode) *enterEventMode = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    NOT_SUPPORTED(lookup(c), "co-simulation only, no model exchange");
}

EXPORT fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 time)
{
    (void)time;
    NOT_SUPPORTED(lookup(c), "co-simulation only, no model exchange");
}

EXPORT fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 x[], size_t nx)
{
    (void)x, (void)nx;
    NOT_SUPPORTED(lookup(c), "co-simulation only, no model exchange");
}

EXPORT fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 derivatives[], size_t nx)
{
    for (size_t i = 0; derivatives && i < nx; i++) derivatives[i] = 0.0;
    NOT_SUPPORTED(lookup(c), "co-simulation only, no model exchange");
}

EXPORT fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 eventIndicators[], size_t ni)
{
    for (size_t i = 0; eventIndicators && i < ni; i++) eventIndicators[i] = 0.0;
    NOT_SUPPORTED(lookup(c), "co-simulation only, no model exchange");
}

EXPORT fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t nx)
{
    for (size_t i = 0; x && i < nx; i++) x[i] = 0.0;
    NOT_SUPPORTED(lookup(c), "co-simulation only, no model exchange");
}

EXPORT fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 nominals[], size_t nx)
{
    for (size_t i = 0; nominals && i < nx; i++) nominals[i] = 0.0;
    NOT_SUPPORTED(lookup(c), "co-simulation only, no model exchange");
}

EXPORT fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n)
{
    if (n) *n = 0;
    NOT_SUPPORTED(lookup(c), "co-simulation only, no model exchange");
}

EXPORT fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n)
{
    if (n) *n = 0;
    NOT_SUPPORTED(lookup(c), "co-simulation only, no model exchange");
}

EXPORT fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clockReference,
                                             fmi3Float64 activationTime)
{
    (void)clockReference, (void)activationTime;
    NOT_SUPPORTED(lookup(c), "co-simulation only, no scheduled execution");
}

/* ---------------------------------------------------------------------------------- */
/* FMU state                                                                          */

static state_t *find_state(const void *s)
{
    if (!s) return NULL;
    pthread_mutex_lock(&g_lock);
    state_t *st = g_states;
    while (st && (const void *)st != s) st = st->next;
    pthread_mutex_unlock(&g_lock);
    return st && st->magic == STATE_MAGIC ? st : NULL;
}

static state_t *new_state(instance_t *in, PyObj object, int mode)
{
    state_t *st = calloc(1, sizeof *st);
    if (!st) return NULL;
    st->magic = STATE_MAGIC;
    st->owner = in;
    st->mode = mode;
    st->object = object;
    pthread_mutex_lock(&g_lock);
    st->next = g_states;
    g_states = st;
    pthread_mutex_unlock(&g_lock);
    return st;
}

static void free_state(state_t *st)
{
    pthread_mutex_lock(&g_lock);
    state_t **link = &g_states;
    while (*link && *link != st) link = &(*link)->next;
    if (*link) *link = st->next;
    pthread_mutex_unlock(&g_lock);
    if (st->object) P.DecRef(st->object);
    if (st->bytes) P.DecRef(st->bytes);
    st->magic = 0;
    free(st);
}

static void free_states_of(instance_t *in)
{
    lic_gil_t gil = lic_gil_enter();
    for (;;) {
        pthread_mutex_lock(&g_lock);
        state_t *st = g_states;
        while (st && st->owner != in) st = st->next;
        pthread_mutex_unlock(&g_lock);
        if (!st) break;
        free_state(st);
    }
    lic_gil_leave(gil);
}

static const char *NOT_A_STATE =
    "is not an FMU state of this FMU (made by fmi3GetFMUState or fmi3DeserializeFMUState and not freed)";

EXPORT fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *s)
{
    instance_t *in = lookup(c);
    if (!in) return fmi3Error;
    if (!s) return refuse(in, "fmi3GetFMUState: FMUState is a NULL pointer");
    lic_gil_t gil = lic_gil_enter();
    fmi3Status status = fmi3OK;
    PyObj object = lic_call_method(in->slave, "_get_fmu_state", NULL);
    if (!object) {
        status = python_error(in, "fmi3GetFMUState");
    } else {
        drain(in);
        state_t *st = find_state(*s);
        if (st && st->owner == in) { /* a state of this instance: overwritten */
            P.DecRef(st->object);
            if (st->bytes) P.DecRef(st->bytes);
            st->object = object;
            st->bytes = NULL;
            st->mode = in->mode;
        } else if ((st = new_state(in, object, in->mode))) {
            *s = st;
        } else {
            P.DecRef(object);
            status = refuse(in, "fmi3GetFMUState: out of memory");
        }
    }
    lic_gil_leave(gil);
    return status;
}

EXPORT fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState s)
{
    instance_t *in = lookup(c);
    if (!in) return fmi3Error;
    state_t *st = find_state(s);
    if (!st) return refuse(in, "fmi3SetFMUState: the FMUState %p %s; nothing was changed", s, NOT_A_STATE);
    lic_gil_t gil = lic_gil_enter();
    PyObj args = P.TupleNew(1);
    fmi3Status status;
    if (args) {
        P.IncRef(st->object);
        P.TupleSetItem(args, 0, st->object);
        status = call_slave(in, "fmi3SetFMUState", "_set_fmu_state", args, fmi3OK);
        P.DecRef(args);
    } else {
        status = python_error(in, "fmi3SetFMUState");
    }
    if (refresh_table(in) != 0) status = python_error(in, "fmi3SetFMUState"); /* sizes may have changed */
    lic_gil_leave(gil);
    if (status <= fmi3Warning) in->mode = st->mode == M_CONFIGURATION ? M_INSTANTIATED : st->mode;
    return status;
}

EXPORT fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *s)
{
    instance_t *in = lookup(c);
    if (!in) return fmi3Error;
    if (!s) return refuse(in, "fmi3FreeFMUState: FMUState is a NULL pointer");
    if (!*s) return fmi3OK;
    state_t *st = find_state(*s);
    if (!st) return refuse(in, "fmi3FreeFMUState: the FMUState %p %s", *s, NOT_A_STATE);
    lic_gil_t gil = lic_gil_enter();
    free_state(st);
    lic_gil_leave(gil);
    *s = NULL;
    return fmi3OK;
}

static PyObj state_bytes(instance_t *in, state_t *st)
{
    if (st->bytes) return st->bytes;
    PyObj args = P.TupleNew(1);
    if (!args) return NULL;
    P.IncRef(st->object);
    P.TupleSetItem(args, 0, st->object);
    PyObj bytes = lic_call_method(in->cls, "_fmu_state_to_bytes", args);
    P.DecRef(args);
    if (bytes && P.BytesSize(bytes) < 0) {
        P.DecRef(bytes);
        bytes = NULL;
    }
    st->bytes = bytes;
    return bytes;
}

EXPORT fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState s, size_t *size)
{
    instance_t *in = lookup(c);
    if (size) *size = 0;
    if (!in) return fmi3Error;
    if (!size) return refuse(in, "fmi3SerializedFMUStateSize: size is a NULL pointer");
    state_t *st = find_state(s);
    if (!st) return refuse(in, "fmi3SerializedFMUStateSize: the FMUState %p %s", s, NOT_A_STATE);
    lic_gil_t gil = lic_gil_enter();
    fmi3Status status = fmi3OK;
    PyObj bytes = state_bytes(in, st);
    if (bytes) *size = (size_t)P.BytesSize(bytes);
    else status = python_error(in, "fmi3SerializedFMUStateSize");
    drain(in);
    lic_gil_leave(gil);
    return status;
}

EXPORT fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState s, fmi3Byte out[], size_t size)
{
    instance_t *in = lookup(c);
    if (!in) return fmi3Error;
    state_t *st = find_state(s);
    if (!st) return refuse(in, "fmi3SerializeFMUState: the FMUState %p %s", s, NOT_A_STATE);
    if (!out && size) return refuse(in, "fmi3SerializeFMUState: serializedState is a NULL pointer");
    lic_gil_t gil = lic_gil_enter();
    fmi3Status status = fmi3OK;
    PyObj bytes = state_bytes(in, st);
    if (!bytes) {
        status = python_error(in, "fmi3SerializeFMUState");
    } else if ((size_t)P.BytesSize(bytes) != size) {
        status = refuse(in, "fmi3SerializeFMUState: size = %zu, but the state has %zd bytes "
                        "(fmi3SerializedFMUStateSize)", size, P.BytesSize(bytes));
    } else if (size) {
        memcpy(out, P.BytesAsString(bytes), size);
    }
    drain(in);
    lic_gil_leave(gil);
    return status;
}

EXPORT fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte serialized[], size_t size, fmi3FMUState *s)
{
    instance_t *in = lookup(c);
    if (!in) return fmi3Error;
    if (!s) return refuse(in, "fmi3DeserializeFMUState: FMUState is a NULL pointer");
    if (!serialized && size) return refuse(in, "fmi3DeserializeFMUState: serializedState is a NULL pointer");
    if (size > (size_t)PTRDIFF_MAX) return refuse(in, "fmi3DeserializeFMUState: size = %zu is too large", size);
    lic_gil_t gil = lic_gil_enter();
    fmi3Status status = fmi3OK;
    PyObj args = P.TupleNew(1);
    PyObj bytes = args ? P.BytesFromStringAndSize(size ? (const char *)serialized : "", (lic_ssize_t)size) : NULL;
    PyObj object = NULL;
    if (bytes) {
        P.TupleSetItem(args, 0, bytes);
        object = lic_call_method(in->cls, "_fmu_state_from_bytes", args);
    }
    if (args) P.DecRef(args);
    if (!object) {
        status = python_error(in, "fmi3DeserializeFMUState (not a serialized state of this FMU)");
    } else {
        state_t *st = new_state(in, object, M_STEP);
        if (st) *s = st;
        else {
            P.DecRef(object);
            status = refuse(in, "fmi3DeserializeFMUState: out of memory");
        }
    }
    drain(in);
    lic_gil_leave(gil);
    return status;
}
