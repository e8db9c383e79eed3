/*
 * fmi2_functions.c -- the FMI 2.0 co-simulation functions of the FMUs, implemented over
 * the embedded (or the host's) CPython: the FMUs' binaries/linux64/<modelIdentifier>.so.
 *
 * The slaves are pythonfmu slaves (pythonfmu.Fmi2Slave subclasses); pythonfmu builds them
 * and their modelDescription.xml. This file does what pythonfmu's C++ export library would
 * do at run time -- which is therefore never loaded -- and what it leaves out:
 *
 *  - every function checks its instance, its arguments and the FMI state machine before
 *    anything reaches Python: unknown value references, a variable of another type, an
 *    output, a fixed parameter after initialisation, NULL arrays, non-UTF-8 strings, NaN
 *    or non-positive step sizes, a doStep outside stepping mode, an FMU state this FMU did
 *    not make: fmi2Error with a message naming what was wrong; nothing is changed;
 *  - a Python exception in the slave becomes fmi2Error with its text (and traceback when
 *    logging is on); the instance stays usable; fmi2Fatal is never returned;
 *  - messages of status Warning and worse always reach the host's logger; the others when
 *    logging is on (loggingOn, fmi2SetDebugLogging and its categories). The text is passed
 *    as "%s" argument, never as the printf format;
 *  - a slave method's result gives the status (lic_result_status): doStep's False is
 *    fmi2Discard (as pythonfmu), fmu_common.protocol.ERROR is fmi2Error;
 *  - fmi2Reset builds a new slave object, as pythonfmu does (the slaves rely on it);
 *  - instances of a slave class with exclusive_instance_name (the controller) cannot share
 *    an instance name while both live (bridge.py);
 *  - fmi2FreeInstance of an initialised, not terminated instance calls the slave's
 *    terminate() first (it releases the controller's memory file);
 *  - Python is never finalized (python_runtime.c);
 *  - Real variables that the slave keeps in arrays it shares with the layer
 *    (fmu_common.shared, declared by its fmi_shared_reals()) are read and written in C,
 *    without entering Python, while the instance is stepping.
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

#include "fmi2_loader_types.h"
#include "python_runtime.h"

#define EXPORT __attribute__((visibility("default")))
#define P lic_py
#define INSTANCE_MAGIC 0x4c494346u /* "LICF" */
#define STATE_MAGIC 0x4c494353u    /* "LICS" */
#define TEXT_SIZE 8192
#define VR_CACHE 8
#define MAX_VARIABLES (1u << 20)

enum { M_INSTANTIATED, M_INIT, M_STEP, M_TERMINATED };
static const char *const MODE_TEXT[] = {
    "the instance is not initialised (call fmi2EnterInitializationMode and fmi2ExitInitializationMode first)",
    "the instance is in initialization mode (call fmi2ExitInitializationMode first)",
    "the instance is initialised (stepping)",
    "the instance is terminated (call fmi2Reset to run again)"};

enum { T_REAL, T_INTEGER, T_BOOLEAN, T_STRING };
static const char *const TYPE_NAME[] = {"Real", "Integer", "Boolean", "String"};
enum { C_PARAMETER, C_CALCULATED, C_INPUT, C_OUTPUT, C_LOCAL, C_INDEPENDENT };
enum { V_CONSTANT, V_FIXED, V_TUNABLE, V_DISCRETE, V_CONTINUOUS };

/* the slave's methods called on the hot path, looked up once per slave object */
enum { GET_REAL, GET_INTEGER, GET_BOOLEAN, GET_STRING, SET_REAL, SET_INTEGER, SET_BOOLEAN, SET_STRING,
       DO_STEP, NMETHODS };
static const char *const METHOD[] = {"get_real", "get_integer", "get_boolean", "get_string", "set_real",
                                     "set_integer", "set_boolean", "set_string", "do_step"};

typedef struct {
    signed char present, type, causality, variability, settable;
    char *name;
} var_t;

/* a Real the slave shares (fmu_common.shared): where its value is, and what a read or a
 * write of it may do natively */
enum { S_READ = 1, S_WRITE = 2, S_INVALIDATES = 4, S_REFRESH = 8 };
typedef struct {
    double *at;
    int flags;
} shared_t;

/* value references of a request as a Python tuple, and (tuple,) as call arguments */
typedef struct {
    size_t n;
    fmi2ValueReference *vrs;
    PyObj tuple, args;
} vr_entry_t;

typedef struct instance {
    unsigned int magic;
    struct instance *next;
    char *name;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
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
    PyObj strings; /* the bytes behind the last fmi2GetString's pointers */
    shared_t *shared; /* by value reference (nvars entries), or NULL: nothing served natively */
    PyObj shared_pins; /* the declaration: keeps the shared arrays alive and unresized */
    int (*refresh)(double *);
    double *refresh_arg, *stale;
    double last_time;
    int wants_to_terminate;
    int errors_on_stderr;
} instance_t;

typedef struct state {
    unsigned int magic;
    struct state *next;
    instance_t *owner;
    int mode;
    PyObj object, bytes;
} state_t;

static pthread_mutex_t g_lock = PTHREAD_MUTEX_INITIALIZER; /* the two lists below */
static instance_t *g_instances = NULL;
static state_t *g_states = NULL;
static PyObj g_class = NULL; /* slave class of this library's FMU, and where it came from */
static char g_class_resources[PATH_MAX];

/* ---------------------------------------------------------------------------------- */
/* instances, logging                                                                 */

static instance_t *lookup(fmi2Component c)
{
    if (!c) return NULL;
    pthread_mutex_lock(&g_lock);
    instance_t *in = g_instances;
    while (in && (void *)in != c) in = in->next;
    pthread_mutex_unlock(&g_lock);
    return in && in->magic == INSTANCE_MAGIC ? in : NULL;
}

static const char *category_of(fmi2Status s)
{
    switch (s) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    case fmi2Fatal: return "logStatusFatal";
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

#define MAX_ERRORS_ON_STDERR 20

/* to the host's logger: Warning and worse always, the rest when logging is on. In a host
 * that is not a Python process errors also go to stderr (the first 20 of an instance):
 * C/C++ engines often show FMU messages only in a debug mode (ecos: -l debug). */
static void emit(instance_t *in, fmi2Status s, const char *category, const char *text)
{
    if (s >= fmi2Error && !lic_in_python_host() && in->errors_on_stderr < MAX_ERRORS_ON_STDERR) {
        in->errors_on_stderr++;
        fprintf(stderr, "[%s] %s%s\n", in->name, text,
                in->errors_on_stderr == MAX_ERRORS_ON_STDERR ? " (further errors of this instance: "
                                                               "only to the host's logger)" : "");
    }
    if (!in->logger) return;
    if (s < fmi2Warning && (!in->logging_on || !category_enabled(in, category))) return;
    in->logger(in->env, in->name, s, category ? category : category_of(s), "%s", text);
}

static void emitf(instance_t *in, fmi2Status s, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static void emitf(instance_t *in, fmi2Status s, const char *fmt, ...)
{
    char text[TEXT_SIZE];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    emit(in, s, NULL, text);
}

/* an fmi2Error with its message */
static fmi2Status refuse(instance_t *in, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static fmi2Status refuse(instance_t *in, const char *fmt, ...)
{
    char text[TEXT_SIZE];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    emit(in, fmi2Error, NULL, text);
    return fmi2Error;
}
#define REFUSE refuse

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
        if (status < fmi2OK || status > fmi2Fatal) status = fmi2OK;
        if (status == fmi2Fatal) status = fmi2Error; /* the instance goes on: not fatal */
        emit(in, (fmi2Status)status, category[0] ? category : NULL, text);
    }
    if (P.ListSetSlice(in->queue, 0, n, NULL) != 0) P.ErrClear();
}

/* a Python exception of the slave: logged, fmi2Error (GIL held) */
static fmi2Status python_error(instance_t *in, const char *function)
{
    char text[TEXT_SIZE];
    lic_describe_exception(text, sizeof text, in->logging_on);
    drain(in);
    return REFUSE(in, "%s: %s", function, text);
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

static void free_variables(instance_t *in)
{
    for (size_t i = 0; i < in->nvars; i++) free(in->vars[i].name);
    free(in->vars);
    in->vars = NULL;
    in->nvars = 0;
}

/* GIL held: no variable served natively any more */
static void drop_shared(instance_t *in)
{
    free(in->shared);
    in->shared = NULL;
    if (in->shared_pins) P.DecRef(in->shared_pins);
    in->shared_pins = NULL;
    in->refresh = NULL;
    in->refresh_arg = in->stale = NULL;
}

/* GIL held: drop the Python objects of the current slave */
static void drop_slave(instance_t *in)
{
    drop_shared(in);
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

/* GIL held: make `slave` (a new reference) the instance's slave: its methods, log queue and
 * variable table. 0 on success; on failure the exception is pending and nothing changed. */
static int adopt_slave(instance_t *in, PyObj slave)
{
    PyObj method[NMETHODS] = {0}, queue = NULL, table = NULL;
    var_t *vars = NULL;
    size_t nvars = 0;
    for (int k = 0; k < NMETHODS; k++)
        if (!(method[k] = P.ObjectGetAttrString(slave, METHOD[k]))) goto fail;
    if (!(queue = lic_call_method(slave, "_get_log_queue", NULL))) goto fail;
    PyObj variables = lic_bridge("variables");
    PyObj args = variables ? P.TupleNew(1) : NULL;
    if (!args) goto fail;
    P.IncRef(slave);
    P.TupleSetItem(args, 0, slave);
    table = P.ObjectCall(variables, args, NULL);
    P.DecRef(args);
    if (!table) goto fail;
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
        if (P.ErrOccurred()) goto fail;
        free(v->name);
        v->name = strdup(name);
        v->present = v->type >= T_REAL && v->type <= T_STRING;
    }
    P.DecRef(table);
    drop_slave(in);
    free_variables(in);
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
    if (table) P.DecRef(table);
    if (vars) {
        for (size_t i = 0; i < nvars; i++) free(vars[i].name);
        free(vars);
    }
    return -1;
}

/* ---------------------------------------------------------------------------------- */
/* value references                                                                   */

static const char *cannot_set(const instance_t *in, const var_t *v)
{
    if (in->mode == M_TERMINATED) return "the instance is terminated (call fmi2Reset first)";
    if (v->causality == C_OUTPUT) return "it is an output, computed by the FMU";
    if (v->causality == C_CALCULATED || v->causality == C_LOCAL || v->causality == C_INDEPENDENT)
        return "it is computed by the FMU (calculated parameter or local variable)";
    if (v->variability == V_CONSTANT) return "it is a constant";
    if (!v->settable) return "it has no setter in the slave";
    if (v->causality == C_PARAMETER && v->variability == V_FIXED && in->mode == M_STEP)
        return "it is a fixed parameter: set it before fmi2ExitInitializationMode (after fmi2Instantiate "
               "or fmi2Reset)";
    return NULL;
}

/* every value reference known and of `type`; for a set also settable now. 0 if all are. */
static int check_references(instance_t *in, const char *function, const fmi2ValueReference vr[], size_t n,
                            int type, int setting)
{
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= in->nvars || !in->vars[vr[i]].present) {
            REFUSE(in, "%s: unknown value reference %u (this FMU's are 0 to %zu); nothing was %s", function,
                   vr[i], in->nvars ? in->nvars - 1 : 0, setting ? "set" : "read");
            return -1;
        }
        const var_t *v = &in->vars[vr[i]];
        if (v->type != type) {
            REFUSE(in, "%s: value reference %u is %s, of type %s; nothing was %s", function, vr[i], v->name,
                   TYPE_NAME[(int)v->type], setting ? "set" : "read");
            return -1;
        }
        const char *why = setting ? cannot_set(in, v) : NULL;
        if (why) {
            REFUSE(in, "%s: %s cannot be set: %s; nothing was set", function, v->name, why);
            return -1;
        }
    }
    return 0;
}

/* GIL held: the cached tuple of these value references (a new one when not cached) */
static vr_entry_t *references(instance_t *in, const fmi2ValueReference vr[], size_t n)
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
    fmi2ValueReference *copy = malloc(n ? n * sizeof *vr : 1);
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
/* shared Reals: served in C while stepping                                           */

/* GIL held: (re)read what the slave shares (bridge.shared_reals); any problem with the
 * declaration leaves nothing shared (everything then goes through the slave's Python) and
 * is logged as a warning */
static void load_shared(instance_t *in)
{
    drop_shared(in);
    PyObj f = lic_bridge("shared_reals");
    PyObj args = f ? P.TupleNew(1) : NULL;
    if (!args) {
        P.ErrClear();
        return;
    }
    P.IncRef(in->slave);
    P.TupleSetItem(args, 0, in->slave);
    PyObj d = P.ObjectCall(f, args, NULL);
    P.DecRef(args);
    if (!d) {
        char text[TEXT_SIZE];
        lic_describe_exception(text, sizeof text, in->logging_on);
        emitf(in, fmi2Warning, "the slave's fmi_shared_reals() failed (%s); its variables are "
              "served through Python", text);
        return;
    }
    if (d == P.None) {
        P.DecRef(d);
        return;
    }
    const char *problem = NULL;
    shared_t *shared = calloc(in->nvars ? in->nvars : 1, sizeof *shared);
    PyObj entries = P.TupleSize(d) == 5 ? P.TupleGetItem(d, 1) : NULL;
    lic_ssize_t n = entries ? P.ListSize(entries) : -1;
    void *refresh = NULL, *refresh_arg = NULL, *stale = NULL;
    if (!shared) problem = "out of memory";
    else if (n < 0) problem = "not (pins, [(vr, address, flags)], refresh, argument, stale)";
    else {
        refresh = P.LongAsVoidPtr(P.TupleGetItem(d, 2));
        refresh_arg = P.LongAsVoidPtr(P.TupleGetItem(d, 3));
        stale = P.LongAsVoidPtr(P.TupleGetItem(d, 4));
        if (P.ErrOccurred()) problem = "a refresh or stale address is not an int";
        else if (refresh && !refresh_arg) problem = "a refresh function without its argument";
    }
    for (lic_ssize_t i = 0; !problem && i < n; i++) {
        PyObj e = P.ListGetItem(entries, i);
        unsigned long vr = e ? (unsigned long)P.LongAsLong(P.TupleGetItem(e, 0)) : 0;
        void *at = e ? P.LongAsVoidPtr(P.TupleGetItem(e, 1)) : NULL;
        long flags = e ? P.LongAsLong(P.TupleGetItem(e, 2)) : 0;
        if (!e || P.ErrOccurred() || !at) problem = "an entry is not (vr, address, flags)";
        else if (vr >= in->nvars || !in->vars[vr].present || in->vars[vr].type != T_REAL)
            problem = "an entry's value reference is not a Real variable of the slave";
        else if (((flags & S_INVALIDATES) && !stale) || ((flags & S_REFRESH) && (!stale || !refresh)))
            problem = "an invalidating or refreshed entry without a stale cell or refresh function";
        else {
            shared[vr].at = (double *)at;
            shared[vr].flags = (int)flags;
        }
    }
    if (problem) {
        P.ErrClear();
        free(shared);
        P.DecRef(d);
        emitf(in, fmi2Warning, "the slave's fmi_shared_reals() declaration is not usable (%s); its "
              "variables are served through Python", problem);
        return;
    }
    in->shared = shared;
    in->shared_pins = d;
    *(void **)(&in->refresh) = refresh;
    in->refresh_arg = (double *)refresh_arg;
    in->stale = (double *)stale;
}

/* all of vr[] shared and readable: their values into v (1); else 0, nothing read. No GIL. */
static int native_get(instance_t *in, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{
    int refresh = 0;
    for (size_t i = 0; i < n; i++) {
        int flags = in->shared[vr[i]].flags;
        if (!(flags & S_READ)) return 0;
        refresh |= flags & S_REFRESH;
    }
    if (refresh && *in->stale != 0.0 && (in->refresh(in->refresh_arg) != 0 || *in->stale != 0.0))
        return 0; /* the slave's Python computes it (and says why not) */
    for (size_t i = 0; i < n; i++) v[i] = *in->shared[vr[i]].at;
    return 1;
}

/* all of vr[] shared and writable: v written (1); else 0, nothing written. No GIL. */
static int native_set(instance_t *in, const fmi2ValueReference vr[], size_t n, const fmi2Real v[])
{
    for (size_t i = 0; i < n; i++)
        if (!(in->shared[vr[i]].flags & S_WRITE)) return 0;
    for (size_t i = 0; i < n; i++) {
        const shared_t *s = &in->shared[vr[i]];
        if (!(s->flags & S_INVALIDATES)) {
            *s->at = v[i];
        } else if (!(*s->at == v[i])) { /* a change (or NaN) invalidates what depends on it */
            *s->at = v[i];
            *in->stale = 1.0;
        }
    }
    return 1;
}

/* ---------------------------------------------------------------------------------- */
/* get and set                                                                        */

typedef union {
    fmi2Real *r;
    fmi2Integer *i;
    fmi2Boolean *b;
    fmi2String *s;
    void *any;
} values_t;

static void zero_fill(int type, values_t v, size_t n)
{
    for (size_t i = 0; v.any && i < n; i++) {
        switch (type) {
        case T_REAL: v.r[i] = 0.0; break;
        case T_INTEGER: v.i[i] = 0; break;
        case T_BOOLEAN: v.b[i] = fmi2False; break;
        default: v.s[i] = ""; break;
        }
    }
}

/* GIL held */
static fmi2Status get_values(instance_t *in, const char *function, int type, const fmi2ValueReference vr[],
                             size_t n, values_t v)
{
    vr_entry_t *e = references(in, vr, n);
    if (!e) return python_error(in, function);
    PyObj result = P.ObjectCall(in->method[GET_REAL + type], e->args, NULL);
    if (!result) return python_error(in, function);
    fmi2Status status = fmi2OK;
    lic_ssize_t got = P.ListSize(result);
    int is_list = got >= 0;
    if (!is_list) {
        P.ErrClear();
        got = P.SequenceSize(result);
    }
    if (got != (lic_ssize_t)n) {
        if (got < 0) P.ErrClear();
        P.DecRef(result);
        drain(in);
        return REFUSE(in, "%s: the slave's %s returned %zd values for %zu value references", function,
                      METHOD[GET_REAL + type], got, n);
    }
    PyObj strings = NULL;
    if (type == T_STRING && !(strings = P.ListNew(0))) {
        P.DecRef(result);
        return python_error(in, function);
    }
    for (size_t i = 0; i < n && status == fmi2OK; i++) {
        PyObj item = is_list ? P.ListGetItem(result, (lic_ssize_t)i) : P.SequenceGetItem(result, (lic_ssize_t)i);
        if (!item) {
            status = python_error(in, function);
            break;
        }
        switch (type) {
        case T_REAL: {
            double x = P.FloatAsDouble(item);
            if (x == -1.0 && P.ErrOccurred()) status = python_error(in, function);
            else v.r[i] = x;
            break;
        }
        case T_INTEGER: {
            long x = P.LongAsLong(item);
            if (x == -1 && P.ErrOccurred()) status = python_error(in, function);
            else if (x < INT_MIN || x > INT_MAX)
                status = REFUSE(in, "%s: %s = %ld does not fit an fmi2Integer", function, in->vars[vr[i]].name, x);
            else v.i[i] = (fmi2Integer)x;
            break;
        }
        case T_BOOLEAN: {
            int x = P.ObjectIsTrue(item);
            if (x < 0) status = python_error(in, function);
            else v.b[i] = x ? fmi2True : fmi2False;
            break;
        }
        default: {
            PyObj bytes = P.UnicodeAsEncodedString(item, "utf-8", "surrogateescape");
            if (!bytes || P.ListAppend(strings, bytes) != 0) status = python_error(in, function);
            else v.s[i] = P.BytesAsString(bytes);
            if (bytes) P.DecRef(bytes);
            break;
        }
        }
        if (!is_list) P.DecRef(item);
    }
    P.DecRef(result);
    if (type == T_STRING) {
        if (status == fmi2OK) {
            if (in->strings) P.DecRef(in->strings);
            in->strings = strings;
        } else {
            P.DecRef(strings);
        }
    }
    drain(in);
    if (status != fmi2OK) zero_fill(type, v, n);
    return status;
}

/* GIL held */
static fmi2Status set_values(instance_t *in, const char *function, int type, const fmi2ValueReference vr[],
                             size_t n, const void *values)
{
    vr_entry_t *e = references(in, vr, n);
    if (!e) return python_error(in, function);
    PyObj list = P.ListNew((lic_ssize_t)n);
    if (!list) return python_error(in, function);
    for (size_t i = 0; i < n; i++) {
        PyObj item = NULL;
        switch (type) {
        case T_REAL: item = P.FloatFromDouble(((const fmi2Real *)values)[i]); break;
        case T_INTEGER: item = P.LongFromLong(((const fmi2Integer *)values)[i]); break;
        case T_BOOLEAN: item = P.BoolFromLong(((const fmi2Boolean *)values)[i] != fmi2False); break;
        default: {
            const char *s = ((const fmi2String *)values)[i];
            if (!s) {
                P.DecRef(list);
                return REFUSE(in, "%s: the value for %s is a NULL pointer; nothing was set", function,
                              in->vars[vr[i]].name);
            }
            item = P.UnicodeDecodeUTF8(s, (lic_ssize_t)strlen(s), "strict");
            if (!item) {
                P.ErrClear();
                P.DecRef(list);
                return REFUSE(in, "%s: the value for %s is not valid UTF-8 text; nothing was set", function,
                              in->vars[vr[i]].name);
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
    PyObj result = P.ObjectCall(in->method[SET_REAL + type], args, NULL);
    P.DecRef(args);
    if (!result) return python_error(in, function);
    int status = lic_result_status(result, fmi2OK);
    P.DecRef(result);
    drain(in);
    return (fmi2Status)status;
}

static fmi2Status get_common(fmi2Component c, const char *function, int type, const fmi2ValueReference vr[],
                             size_t n, values_t v)
{
    instance_t *in = lookup(c);
    if (!in) {
        zero_fill(type, v, n);
        return fmi2Error;
    }
    if (n == 0) return fmi2OK;
    if (!vr || !v.any) return REFUSE(in, "%s: NULL array for %zu values", function, n);
    if (check_references(in, function, vr, n, type, 0) != 0) {
        zero_fill(type, v, n);
        return fmi2Error;
    }
    if (type == T_REAL && in->shared && in->mode == M_STEP && native_get(in, vr, n, v.r)) return fmi2OK;
    lic_gil_t gil = lic_gil_enter();
    fmi2Status s = get_values(in, function, type, vr, n, v);
    lic_gil_leave(gil);
    return s;
}

static fmi2Status set_common(fmi2Component c, const char *function, int type, const fmi2ValueReference vr[],
                             size_t n, const void *values)
{
    instance_t *in = lookup(c);
    if (!in) return fmi2Error;
    if (n == 0) return fmi2OK;
    if (!vr || !values) return REFUSE(in, "%s: NULL array for %zu values; nothing was set", function, n);
    if (check_references(in, function, vr, n, type, 1) != 0) return fmi2Error;
    if (type == T_REAL && in->shared && in->mode == M_STEP && native_set(in, vr, n, values)) return fmi2OK;
    lic_gil_t gil = lic_gil_enter();
    fmi2Status s = set_values(in, function, type, vr, n, values);
    lic_gil_leave(gil);
    return s;
}

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{
    values_t values = {.r = v};
    return get_common(c, "fmi2GetReal", T_REAL, vr, n, values);
}

EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[])
{
    values_t values = {.i = v};
    return get_common(c, "fmi2GetInteger", T_INTEGER, vr, n, values);
}

EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[])
{
    values_t values = {.b = v};
    return get_common(c, "fmi2GetBoolean", T_BOOLEAN, vr, n, values);
}

EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[])
{
    values_t values = {.s = v};
    return get_common(c, "fmi2GetString", T_STRING, vr, n, values);
}

EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[])
{
    return set_common(c, "fmi2SetReal", T_REAL, vr, n, v);
}

EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[])
{
    return set_common(c, "fmi2SetInteger", T_INTEGER, vr, n, v);
}

EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[])
{
    return set_common(c, "fmi2SetBoolean", T_BOOLEAN, vr, n, v);
}

EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[])
{
    return set_common(c, "fmi2SetString", T_STRING, vr, n, v);
}

/* ---------------------------------------------------------------------------------- */
/* life cycle                                                                         */

EXPORT const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

EXPORT const char *fmi2GetVersion(void) { return fmi2Version; }

static void log_plain(fmi2CallbackLogger logger, fmi2ComponentEnvironment env, const char *name, fmi2Status s,
                      const char *text)
{
    if (logger) logger(env, name ? name : "", s, category_of(s), "%s", text);
    /* also on stderr: many hosts show FMU log messages only in a debug mode */
    fprintf(stderr, "[%s] fmi2Instantiate failed: %s\n", name ? name : "", text);
}

/* GIL held: the slave class of the FMU with this resources folder (cached), borrowed */
static PyObj slave_class(const char *resources)
{
    if (g_class && strcmp(g_class_resources, resources) == 0) return g_class;
    PyObj find = lic_bridge("slave_class");
    PyObj args = find ? P.TupleNew(1) : NULL;
    PyObj path = args ? P.UnicodeDecodeFSDefault(resources) : NULL;
    if (!path) {
        if (args) P.DecRef(args);
        return NULL;
    }
    P.TupleSetItem(args, 0, path);
    PyObj cls = P.ObjectCall(find, args, NULL);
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

/* GIL held: a new slave object for the instance (bridge.instantiate or bridge.construct) */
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

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                     fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn)
{
    (void)fmuGUID;
    fmi2CallbackLogger logger = functions ? functions->logger : NULL;
    fmi2ComponentEnvironment env = functions ? functions->componentEnvironment : NULL;
    char text[TEXT_SIZE];
    if (!instanceName || !instanceName[0]) {
        log_plain(logger, env, "", fmi2Error, "instanceName is NULL or empty; give the instance a name");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        snprintf(text, sizeof text, "this FMU supports co-simulation only (fmuType = fmi2CoSimulation), "
                 "not fmuType = %d", (int)fmuType);
        log_plain(logger, env, instanceName, fmi2Error, text);
        return NULL;
    }
    char resources[PATH_MAX];
    lic_resources_dir(fmuResourceLocation, resources, sizeof resources);
    const char *info = NULL;
    if (lic_python_ready(resources, &info) != 0) {
        log_plain(logger, env, instanceName, fmi2Error, lic_python_report());
        return NULL;
    }
    instance_t *in = calloc(1, sizeof *in);
    if (!in || !(in->name = strdup(instanceName))) {
        free(in);
        log_plain(logger, env, instanceName, fmi2Error, "out of memory");
        return NULL;
    }
    in->magic = INSTANCE_MAGIC;
    in->logger = logger;
    in->env = env;
    in->logging_on = loggingOn != fmi2False;
    in->visible = visible != fmi2False;
    in->mode = M_INSTANTIATED;
    in->last_time = NAN;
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
        if (in->cls) P.DecRef(in->cls);
        if (in->token) P.DecRef(in->token);
        lic_gil_leave(gil);
        log_plain(logger, env, instanceName, fmi2Error, text);
        free_instance(in);
        return NULL;
    }
    drain(in);
    lic_gil_leave(gil);
    if (in->logging_on && info && info[0]) emitf(in, fmi2OK, "native FMI layer of fmu_loader, in %s", info);
    pthread_mutex_lock(&g_lock);
    in->next = g_instances;
    g_instances = in;
    pthread_mutex_unlock(&g_lock);
    return in;
}

static void free_states_of(instance_t *in);

EXPORT void fmi2FreeInstance(fmi2Component c)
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
        else python_error(in, "fmi2FreeInstance (terminate)");
        drain(in);
    }
    PyObj release = lic_bridge("release");
    PyObj args = release ? P.TupleNew(1) : NULL;
    if (args) {
        P.IncRef(in->token);
        P.TupleSetItem(args, 0, in->token);
        PyObj r = P.ObjectCall(release, args, NULL);
        if (r) P.DecRef(r);
        P.DecRef(args);
    }
    P.ErrClear();
    drop_slave(in);
    free_variables(in);
    if (in->cls) P.DecRef(in->cls);
    if (in->token) P.DecRef(in->token);
    lic_gil_leave(gil);
    free_instance(in);
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n, const fmi2String categories[])
{
    instance_t *in = lookup(c);
    if (!in) return fmi2Error;
    if (n > 0 && !categories) return REFUSE(in, "fmi2SetDebugLogging: NULL array for %zu categories", n);
    for (size_t i = 0; i < n; i++)
        if (!categories[i]) return REFUSE(in, "fmi2SetDebugLogging: category %zu is a NULL pointer", i);
    char **copy = n ? calloc(n, sizeof *copy) : NULL;
    if (n && !copy) return REFUSE(in, "fmi2SetDebugLogging: out of memory");
    for (size_t i = 0; i < n; i++) copy[i] = strdup(categories[i]);
    for (size_t i = 0; i < in->ncategories; i++) free(in->categories[i]);
    free(in->categories);
    in->categories = copy;
    in->ncategories = n;
    in->logging_on = loggingOn != fmi2False;
    return fmi2OK;
}

/* GIL held: call a slave method without arguments or with `args`; its status */
static fmi2Status call_slave(instance_t *in, const char *function, const char *method, PyObj args, int if_false)
{
    PyObj result = lic_call_method(in->slave, method, args);
    if (!result) return python_error(in, function);
    int status = lic_result_status(result, if_false);
    P.DecRef(result);
    drain(in);
    return (fmi2Status)status;
}

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                                      fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    instance_t *in = lookup(c);
    if (!in) return fmi2Error;
    if (in->mode != M_INSTANTIATED)
        return REFUSE(in, "fmi2SetupExperiment: only allowed after fmi2Instantiate or fmi2Reset; %s",
                      MODE_TEXT[in->mode]);
    if (!isfinite(startTime) || (stopTimeDefined && !isfinite(stopTime)) || (toleranceDefined && !isfinite(tolerance)))
        return REFUSE(in, "fmi2SetupExperiment: startTime = %g, stopTime = %g, tolerance = %g must be finite numbers",
                      startTime, stopTime, tolerance);
    lic_gil_t gil = lic_gil_enter();
    PyObj args = P.TupleNew(3);
    fmi2Status s;
    if (args) {
        P.TupleSetItem(args, 0, P.FloatFromDouble(startTime));
        P.TupleSetItem(args, 1, stopTimeDefined ? P.FloatFromDouble(stopTime) : (P.IncRef(P.None), P.None));
        P.TupleSetItem(args, 2, toleranceDefined ? P.FloatFromDouble(tolerance) : (P.IncRef(P.None), P.None));
        s = call_slave(in, "fmi2SetupExperiment", "setup_experiment", args, fmi2OK);
        P.DecRef(args);
    } else {
        s = python_error(in, "fmi2SetupExperiment");
    }
    lic_gil_leave(gil);
    return s;
}

EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    instance_t *in = lookup(c);
    if (!in) return fmi2Error;
    if (in->mode != M_INSTANTIATED)
        return REFUSE(in, "fmi2EnterInitializationMode: only allowed after fmi2Instantiate or fmi2Reset; %s",
                      MODE_TEXT[in->mode]);
    lic_gil_t gil = lic_gil_enter();
    fmi2Status s = call_slave(in, "fmi2EnterInitializationMode", "enter_initialization_mode", NULL, fmi2OK);
    lic_gil_leave(gil);
    if (s <= fmi2Warning) in->mode = M_INIT;
    return s;
}

EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    instance_t *in = lookup(c);
    if (!in) return fmi2Error;
    if (in->mode != M_INIT)
        return REFUSE(in, "fmi2ExitInitializationMode: only allowed in initialization mode; %s", MODE_TEXT[in->mode]);
    lic_gil_t gil = lic_gil_enter();
    fmi2Status s = call_slave(in, "fmi2ExitInitializationMode", "exit_initialization_mode", NULL, fmi2OK);
    in->mode = M_STEP; /* stepping even after an error: the slave answers every doStep with the reason */
    load_shared(in);
    drain(in);
    lic_gil_leave(gil);
    in->wants_to_terminate = 0;
    return s;
}

EXPORT fmi2Status fmi2Terminate(fmi2Component c)
{
    instance_t *in = lookup(c);
    if (!in) return fmi2Error;
    if (in->mode == M_TERMINATED) return fmi2OK;
    if (in->mode != M_STEP)
        return REFUSE(in, "fmi2Terminate: only allowed after initialisation; %s", MODE_TEXT[in->mode]);
    lic_gil_t gil = lic_gil_enter();
    fmi2Status s = call_slave(in, "fmi2Terminate", "terminate", NULL, fmi2OK);
    lic_gil_leave(gil);
    in->mode = M_TERMINATED;
    return s;
}

EXPORT fmi2Status fmi2Reset(fmi2Component c)
{
    instance_t *in = lookup(c);
    if (!in) return fmi2Error;
    lic_gil_t gil = lic_gil_enter();
    fmi2Status s = fmi2OK;
    PyObj slave = new_slave(in, "construct"); /* pythonfmu's reset: a new slave object */
    if (!slave || adopt_slave(in, slave) != 0) {
        if (slave) P.DecRef(slave);
        s = python_error(in, "fmi2Reset");
    } else {
        drain(in);
        in->mode = M_INSTANTIATED;
        in->last_time = NAN;
        in->wants_to_terminate = 0;
    }
    lic_gil_leave(gil);
    return s;
}

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    instance_t *in = lookup(c);
    if (!in) return fmi2Error;
    if (in->mode != M_STEP) return REFUSE(in, "fmi2DoStep: %s", MODE_TEXT[in->mode]);
    if (!isfinite(t) || !isfinite(h))
        return REFUSE(in, "fmi2DoStep: currentCommunicationPoint = %g and communicationStepSize = %g must be "
                      "finite numbers", t, h);
    if (!(h > 0.0)) return REFUSE(in, "fmi2DoStep: communicationStepSize = %.17g must be > 0", h);
    lic_gil_t gil = lic_gil_enter();
    fmi2Status s;
    PyObj args = P.TupleNew(2);
    PyObj pt = args ? P.FloatFromDouble(t) : NULL, ph = pt ? P.FloatFromDouble(h) : NULL;
    if (ph) {
        P.TupleSetItem(args, 0, pt);
        P.TupleSetItem(args, 1, ph);
        PyObj result = P.ObjectCall(in->method[DO_STEP], args, NULL);
        if (result) {
            s = (fmi2Status)lic_result_status(result, fmi2Discard);
            P.DecRef(result);
            drain(in);
        } else {
            s = python_error(in, "fmi2DoStep");
        }
    } else {
        if (pt) P.DecRef(pt);
        s = python_error(in, "fmi2DoStep");
    }
    if (args) P.DecRef(args);
    lic_gil_leave(gil);
    if (s <= fmi2Warning) {
        in->last_time = t + h;
    } else if (s == fmi2Discard) {
        in->last_time = t;
        in->wants_to_terminate = 1;
    }
    return s;
}

EXPORT fmi2Status fmi2CancelStep(fmi2Component c)
{
    instance_t *in = lookup(c);
    if (!in) return fmi2Error;
    return REFUSE(in, "fmi2CancelStep: not supported (fmi2DoStep never returns fmi2Pending)");
}

/* ---------------------------------------------------------------------------------- */
/* status                                                                             */

EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    instance_t *in = lookup(c);
    if (value) *value = fmi2OK;
    if (!in) return fmi2Error;
    if (!value) return REFUSE(in, "fmi2GetStatus: value is a NULL pointer");
    (void)s;
    emitf(in, fmi2Discard, "fmi2GetStatus: no status of this kind (%d): fmi2DoStep never returns fmi2Pending", (int)s);
    return fmi2Discard;
}

EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    instance_t *in = lookup(c);
    if (value) *value = 0.0;
    if (!in) return fmi2Error;
    if (!value) return REFUSE(in, "fmi2GetRealStatus: value is a NULL pointer");
    if (s == fmi2LastSuccessfulTime) {
        *value = in->last_time;
        return fmi2OK;
    }
    emitf(in, fmi2Discard, "fmi2GetRealStatus: only fmi2LastSuccessfulTime is available, not kind %d", (int)s);
    return fmi2Discard;
}

EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    instance_t *in = lookup(c);
    if (value) *value = 0;
    if (!in) return fmi2Error;
    if (!value) return REFUSE(in, "fmi2GetIntegerStatus: value is a NULL pointer");
    emitf(in, fmi2Discard, "fmi2GetIntegerStatus: no integer status (kind %d)", (int)s);
    return fmi2Discard;
}

EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    instance_t *in = lookup(c);
    if (value) *value = fmi2False;
    if (!in) return fmi2Error;
    if (!value) return REFUSE(in, "fmi2GetBooleanStatus: value is a NULL pointer");
    if (s == fmi2Terminated) {
        *value = in->wants_to_terminate ? fmi2True : fmi2False;
        return fmi2OK;
    }
    emitf(in, fmi2Discard, "fmi2GetBooleanStatus: only fmi2Terminated is available, not kind %d", (int)s);
    return fmi2Discard;
}

EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    instance_t *in = lookup(c);
    if (value) *value = "";
    if (!in) return fmi2Error;
    if (!value) return REFUSE(in, "fmi2GetStringStatus: value is a NULL pointer");
    emitf(in, fmi2Discard, "fmi2GetStringStatus: no string status (kind %d)", (int)s);
    return fmi2Discard;
}

EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                               const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                               fmi2Real dz[])
{
    (void)u, (void)nu, (void)z, (void)dv;
    instance_t *in = lookup(c);
    for (size_t i = 0; dz && i < nz; i++) dz[i] = 0.0;
    if (!in) return fmi2Error;
    return REFUSE(in, "fmi2GetDirectionalDerivative: not supported (providesDirectionalDerivative is false)");
}

EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                              const fmi2Integer order[], const fmi2Real v[])
{
    (void)vr, (void)n, (void)order, (void)v;
    instance_t *in = lookup(c);
    if (!in) return fmi2Error;
    return REFUSE(in, "fmi2SetRealInputDerivatives: not supported (canInterpolateInputs is false)");
}

EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                               const fmi2Integer order[], fmi2Real v[])
{
    (void)vr, (void)order;
    instance_t *in = lookup(c);
    for (size_t i = 0; v && i < n; i++) v[i] = 0.0;
    if (!in) return fmi2Error;
    return REFUSE(in, "fmi2GetRealOutputDerivatives: not supported (maxOutputDerivativeOrder is 0)");
}

/* ---------------------------------------------------------------------------------- */
/* FMU state                                                                          */

/* a state this library made and has not freed (never dereferences an unknown pointer) */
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

/* unlink and free (GIL held) */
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
    "is not an FMU state of this FMU (made by fmi2GetFMUstate or fmi2DeSerializeFMUstate and not freed)";

EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    instance_t *in = lookup(c);
    if (!in) {
        if (s) *s = NULL;
        return fmi2Error;
    }
    if (!s) return REFUSE(in, "fmi2GetFMUstate: FMUstate is a NULL pointer");
    lic_gil_t gil = lic_gil_enter();
    fmi2Status status = fmi2OK;
    PyObj object = lic_call_method(in->slave, "_get_fmu_state", NULL);
    if (!object) {
        status = python_error(in, "fmi2GetFMUstate");
    } else {
        drain(in);
        state_t *st = find_state(*s);
        if (st && st->owner == in) { /* update in place */
            P.DecRef(st->object);
            if (st->bytes) P.DecRef(st->bytes);
            st->object = object;
            st->bytes = NULL;
            st->mode = in->mode;
        } else if ((st = new_state(in, object, in->mode))) {
            *s = st;
        } else {
            P.DecRef(object);
            status = REFUSE(in, "fmi2GetFMUstate: out of memory");
        }
    }
    lic_gil_leave(gil);
    return status;
}

EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s)
{
    instance_t *in = lookup(c);
    if (!in) return fmi2Error;
    state_t *st = find_state(s);
    if (!st) return REFUSE(in, "fmi2SetFMUstate: the FMUstate %p %s; nothing was changed", s, NOT_A_STATE);
    lic_gil_t gil = lic_gil_enter();
    PyObj args = P.TupleNew(1);
    fmi2Status status;
    if (args) {
        P.IncRef(st->object);
        P.TupleSetItem(args, 0, st->object);
        status = call_slave(in, "fmi2SetFMUstate", "_set_fmu_state", args, fmi2OK);
        P.DecRef(args);
    } else {
        status = python_error(in, "fmi2SetFMUstate");
    }
    if (status <= fmi2Warning) {
        in->mode = st->mode;
        in->wants_to_terminate = 0;
    }
    if (in->mode == M_STEP) { /* the slave may share other cells now (or none) */
        load_shared(in);
        drain(in);
    } else {
        drop_shared(in);
    }
    lic_gil_leave(gil);
    return status;
}

EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    instance_t *in = lookup(c);
    if (!in) return fmi2Error;
    if (!s) return REFUSE(in, "fmi2FreeFMUstate: FMUstate is a NULL pointer");
    if (!*s) return fmi2OK;
    state_t *st = find_state(*s);
    if (!st) return REFUSE(in, "fmi2FreeFMUstate: the FMUstate %p %s", *s, NOT_A_STATE);
    lic_gil_t gil = lic_gil_enter();
    free_state(st);
    lic_gil_leave(gil);
    *s = NULL;
    return fmi2OK;
}

/* GIL held: the state's bytes (slave class's _fmu_state_to_bytes), cached; NULL on error */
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

EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size)
{
    instance_t *in = lookup(c);
    if (size) *size = 0;
    if (!in) return fmi2Error;
    if (!size) return REFUSE(in, "fmi2SerializedFMUstateSize: size is a NULL pointer");
    state_t *st = find_state(s);
    if (!st) return REFUSE(in, "fmi2SerializedFMUstateSize: the FMUstate %p %s", s, NOT_A_STATE);
    lic_gil_t gil = lic_gil_enter();
    fmi2Status status = fmi2OK;
    PyObj bytes = state_bytes(in, st);
    if (bytes) *size = (size_t)P.BytesSize(bytes);
    else status = python_error(in, "fmi2SerializedFMUstateSize");
    drain(in);
    lic_gil_leave(gil);
    return status;
}

EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte out[], size_t size)
{
    instance_t *in = lookup(c);
    if (!in) return fmi2Error;
    state_t *st = find_state(s);
    if (!st) return REFUSE(in, "fmi2SerializeFMUstate: the FMUstate %p %s", s, NOT_A_STATE);
    if (!out && size) return REFUSE(in, "fmi2SerializeFMUstate: serializedState is a NULL pointer");
    lic_gil_t gil = lic_gil_enter();
    fmi2Status status = fmi2OK;
    PyObj bytes = state_bytes(in, st);
    if (!bytes) {
        status = python_error(in, "fmi2SerializeFMUstate");
    } else if ((size_t)P.BytesSize(bytes) != size) {
        status = REFUSE(in, "fmi2SerializeFMUstate: size = %zu, but the state has %zd bytes "
                        "(fmi2SerializedFMUstateSize)", size, P.BytesSize(bytes));
    } else if (size) {
        memcpy(out, P.BytesAsString(bytes), size);
    }
    drain(in);
    lic_gil_leave(gil);
    return status;
}

EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[], size_t size,
                                          fmi2FMUstate *s)
{
    instance_t *in = lookup(c);
    if (!in) return fmi2Error;
    if (!s) return REFUSE(in, "fmi2DeSerializeFMUstate: FMUstate is a NULL pointer");
    if (!serialized && size) return REFUSE(in, "fmi2DeSerializeFMUstate: serializedState is a NULL pointer");
    if (size > (size_t)PTRDIFF_MAX) return REFUSE(in, "fmi2DeSerializeFMUstate: size = %zu is too large", size);
    lic_gil_t gil = lic_gil_enter();
    fmi2Status status = fmi2OK;
    PyObj args = P.TupleNew(1);
    PyObj bytes = args ? P.BytesFromStringAndSize(size ? serialized : "", (lic_ssize_t)size) : NULL;
    PyObj object = NULL;
    if (bytes) {
        P.TupleSetItem(args, 0, bytes);
        object = lic_call_method(in->cls, "_fmu_state_from_bytes", args);
    }
    if (args) P.DecRef(args);
    if (!object) {
        status = python_error(in, "fmi2DeSerializeFMUstate (not a serialized state of this FMU)");
    } else {
        state_t *st = new_state(in, object, M_STEP);
        if (st) *s = st;
        else {
            P.DecRef(object);
            status = REFUSE(in, "fmi2DeSerializeFMUstate: out of memory");
        }
    }
    drain(in);
    lic_gil_leave(gil);
    return status;
}
