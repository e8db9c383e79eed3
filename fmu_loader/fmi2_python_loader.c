/*
 * fmi2_python_loader.c -- FMI 2.0 platform binary that finds a Python, then hands over
 * to pythonfmu's library.
 *
 * A pythonfmu FMU's binary (libpythonfmu-export.so) leaves Python's C API symbols
 * unresolved: inside a Python process they resolve against the running interpreter, in a
 * C/C++ host they do not and the host crashes. This loader is the FMU's
 * binaries/linux64/<modelIdentifier>.so instead. At the first fmi2Instantiate it
 *
 *   0. uses the interpreter already running in the process, if there is one (Python
 *      hosts such as fmpy, or a second FMU in the same C host), else tries in order
 *   1. the environment variable LIC_FMU_PYTHON_LIBRARY,
 *   2. the file python-library.txt in the FMU's resources folder,
 *      (each: a libpython3.X.so file, a Python prefix or a virtualenv directory; when set,
 *      it is the only place looked at, a wrong setting is reported, never bypassed)
 *   3. the interpreter the FMU was built with (resources/python-build.cfg, written by
 *      `lic build`: library, home, site-packages of the build environment),
 *   4. the stable-ABI library by name: libpython3.so, then libpython3.X.so.1.0;
 *
 * dlopens the library RTLD_GLOBAL, starts the interpreter with PYTHONHOME set to the
 * library's prefix (after checking the prefix holds the standard library, so Python's
 * start-up cannot abort the host), adds the site-packages directories with
 * site.addsitedir, imports the modules the FMU needs (`require=` lines of
 * python-build.cfg, e.g. numpy), releases the GIL, dlopens pythonfmu's library
 * (binaries/linux64/pythonfmu-export.so) and forwards every FMI 2 function to it.
 *
 * When no Python can be started or a required module is missing, fmi2Instantiate
 * returns NULL and the host's logger receives what was tried and how to fix it.
 *
 * Python's C API is reached only through dlsym, so this file needs no Python headers and
 * works with any Python 3 whose library is found.
 */
#ifndef _GNU_SOURCE
#define _GNU_SOURCE
#endif
#include <dirent.h>
#include <dlfcn.h>
#include <limits.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "fmi2_loader_types.h"

#define EXPORT __attribute__((visibility("default")))

#ifndef LIC_PYTHONFMU_LIBRARY
#define LIC_PYTHONFMU_LIBRARY "pythonfmu-export.so"
#endif
#define ENV_SETTING "LIC_FMU_PYTHON_LIBRARY"
#define USER_FILE "python-library.txt"
#define BUILD_FILE "python-build.cfg"

#if defined(__x86_64__)
#define MULTIARCH "x86_64-linux-gnu"
#elif defined(__aarch64__)
#define MULTIARCH "aarch64-linux-gnu"
#else
#define MULTIARCH "unknown-linux-gnu"
#endif

#define MAX_SITE 16
#define MAX_REQUIRE 16
#define REPORT_SIZE 16384

/* ---------------------------------------------------------------------------------- */
/* state                                                                              */

typedef struct {
    const char *origin;          /* where the setting came from, for the report        */
    char library[PATH_MAX];      /* path of libpython or a soname                       */
    char home[PATH_MAX];         /* Python prefix (PYTHONHOME); "" = derive from library */
    char site[MAX_SITE][PATH_MAX];
    int nsite;
} candidate_t;

typedef struct {
    char library[PATH_MAX];
    char home[PATH_MAX];
    char version[32];
    char site[MAX_SITE][PATH_MAX];
    int nsite;
    char require[MAX_REQUIRE][128];
    int nrequire;
    int present;
} build_config_t;

static pthread_mutex_t g_lock = PTHREAD_MUTEX_INITIALIZER;
static int g_state = 0;            /* 0: not tried, 1: ready, -1: failed, 2: Python ready,
                                      pythonfmu's library unloaded (reload it)            */
static void *g_pythonfmu = NULL;   /* pythonfmu's library, while instances exist           */
static int g_instances = 0;        /* live instances made through this loader              */
static char g_report[REPORT_SIZE]; /* what was tried (failure) or what is used (OK)  */
static size_t g_report_len = 0;

static struct {
    fmi2GetTypesPlatformTYPE *GetTypesPlatform;
    fmi2GetVersionTYPE *GetVersion;
    fmi2SetDebugLoggingTYPE *SetDebugLogging;
    fmi2InstantiateTYPE *Instantiate;
    fmi2FreeInstanceTYPE *FreeInstance;
    fmi2SetupExperimentTYPE *SetupExperiment;
    fmi2EnterInitializationModeTYPE *EnterInitializationMode;
    fmi2ExitInitializationModeTYPE *ExitInitializationMode;
    fmi2TerminateTYPE *Terminate;
    fmi2ResetTYPE *Reset;
    fmi2GetRealTYPE *GetReal;
    fmi2GetIntegerTYPE *GetInteger;
    fmi2GetBooleanTYPE *GetBoolean;
    fmi2GetStringTYPE *GetString;
    fmi2SetRealTYPE *SetReal;
    fmi2SetIntegerTYPE *SetInteger;
    fmi2SetBooleanTYPE *SetBoolean;
    fmi2SetStringTYPE *SetString;
    fmi2GetFMUstateTYPE *GetFMUstate;
    fmi2SetFMUstateTYPE *SetFMUstate;
    fmi2FreeFMUstateTYPE *FreeFMUstate;
    fmi2SerializedFMUstateSizeTYPE *SerializedFMUstateSize;
    fmi2SerializeFMUstateTYPE *SerializeFMUstate;
    fmi2DeSerializeFMUstateTYPE *DeSerializeFMUstate;
    fmi2GetDirectionalDerivativeTYPE *GetDirectionalDerivative;
    fmi2SetRealInputDerivativesTYPE *SetRealInputDerivatives;
    fmi2GetRealOutputDerivativesTYPE *GetRealOutputDerivatives;
    fmi2DoStepTYPE *DoStep;
    fmi2CancelStepTYPE *CancelStep;
    fmi2GetStatusTYPE *GetStatus;
    fmi2GetRealStatusTYPE *GetRealStatus;
    fmi2GetIntegerStatusTYPE *GetIntegerStatus;
    fmi2GetBooleanStatusTYPE *GetBooleanStatus;
    fmi2GetStringStatusTYPE *GetStringStatus;
} F;

/* Python C API, resolved with dlsym (PyObject* as void*) */
typedef void *PyObj;
static struct {
    int (*IsInitialized)(void);
    void (*InitializeEx)(int);
    const char *(*GetVersion)(void);
    void *(*EvalSaveThread)(void);
    int (*GILStateEnsure)(void);
    void (*GILStateRelease)(int);
    PyObj (*CompileString)(const char *, const char *, int);
    PyObj (*EvalCode)(PyObj, PyObj, PyObj);
    PyObj (*DictNew)(void);
    int (*DictSetItemString)(PyObj, const char *, PyObj);
    PyObj (*DictGetItemString)(PyObj, const char *);
    PyObj (*EvalGetBuiltins)(void);
    PyObj (*ListNew)(ptrdiff_t);
    int (*ListAppend)(PyObj, PyObj);
    PyObj (*UnicodeDecodeFSDefault)(const char *);
    PyObj (*UnicodeAsUTF8String)(PyObj);
    char *(*BytesAsString)(PyObj);
    void (*DecRef)(PyObj);
    void (*ErrPrint)(void);
    void (*ErrClear)(void);
} P;

/* ---------------------------------------------------------------------------------- */
/* small helpers                                                                      */

static void report(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static void report(const char *fmt, ...)
{
    if (g_report_len >= sizeof g_report - 1) return;
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(g_report + g_report_len, sizeof g_report - g_report_len, fmt, ap);
    va_end(ap);
    if (n > 0) {
        g_report_len += (size_t)n;
        if (g_report_len > sizeof g_report - 1) g_report_len = sizeof g_report - 1;
    }
}

static int is_file(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

static int is_dir(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0 && S_ISDIR(st.st_mode);
}

static void copy(char *dst, size_t size, const char *src)
{
    snprintf(dst, size, "%s", src ? src : "");
}

static void strip(char *s)
{
    size_t n = strlen(s);
    while (n > 0 && (s[n - 1] == '\n' || s[n - 1] == '\r' || s[n - 1] == ' ' || s[n - 1] == '\t'))
        s[--n] = '\0';
    size_t i = 0;
    while (s[i] == ' ' || s[i] == '\t') i++;
    if (i) memmove(s, s + i, n - i + 1);
}

static void parent_dir(char *path)
{
    char *slash = strrchr(path, '/');
    if (slash == path) path[1] = '\0';
    else if (slash) *slash = '\0';
}

static int ends_with(const char *s, const char *suffix)
{
    size_t n = strlen(s), m = strlen(suffix);
    return n >= m && strcmp(s + n - m, suffix) == 0;
}

static void anchor(void) {}

/* folder of this loader library (binaries/linux64) */
static void loader_dir(char *out, size_t size)
{
    Dl_info info;
    out[0] = '\0';
    if (dladdr((void *)&anchor, &info) && info.dli_fname) {
        char real[PATH_MAX];
        if (realpath(info.dli_fname, real)) copy(out, size, real);
        else copy(out, size, info.dli_fname);
        parent_dir(out);
    }
}

/* resources folder: from the URI the host passes, else <loader>/../../resources */
static void resources_dir(const char *uri, char *out, size_t size)
{
    out[0] = '\0';
    if (uri && strncmp(uri, "file:", 5) == 0) {
        const char *p = uri + 5;
        if (strncmp(p, "///", 3) == 0) p += 2;
        else if (strncmp(p, "//localhost/", 12) == 0) p += 11;
        else if (strncmp(p, "//", 2) == 0) p = NULL; /* remote host: unsupported */
        if (p) {
            size_t j = 0;
            for (size_t i = 0; p[i] && j + 1 < size; i++) {
                if (p[i] == '%' && p[i + 1] && p[i + 2]) {
                    char hex[3] = {p[i + 1], p[i + 2], 0};
                    out[j++] = (char)strtol(hex, NULL, 16);
                    i += 2;
                } else {
                    out[j++] = p[i];
                }
            }
            out[j] = '\0';
            size_t n = strlen(out);
            while (n > 1 && out[n - 1] == '/') out[--n] = '\0';
            if (is_dir(out)) return;
        }
    }
    loader_dir(out, size);
    if (out[0]) {
        parent_dir(out);
        parent_dir(out);
        size_t n = strlen(out);
        snprintf(out + n, size - n, "/resources");
    }
}

/* "3.11.7 (main, ...)" -> "3.11" */
static void major_minor(const char *version, char *out, size_t size)
{
    size_t i = 0;
    int dots = 0;
    out[0] = '\0';
    if (!version) return;
    while (version[i] && i + 1 < size) {
        if (version[i] == '.' && ++dots == 2) break;
        if (!(version[i] == '.' || (version[i] >= '0' && version[i] <= '9'))) break;
        out[i] = version[i];
        i++;
    }
    out[i] = '\0';
}

/* does <home>/lib/python<mm>/ hold the standard library (encodings is what start-up needs)? */
static int has_stdlib(const char *home, const char *mm)
{
    char path[PATH_MAX];
    snprintf(path, sizeof path, "%s/lib/python%s/encodings/__init__.py", home, mm);
    return is_file(path);
}

/* newest lib/python3.N with a standard library under a prefix, "" if none */
static void prefix_version(const char *prefix, char *mm, size_t size)
{
    char lib[PATH_MAX];
    int best = -1;
    snprintf(lib, sizeof lib, "%s/lib", prefix);
    mm[0] = '\0';
    DIR *d = opendir(lib);
    if (!d) return;
    struct dirent *e;
    while ((e = readdir(d))) {
        int minor;
        char tail;
        if (sscanf(e->d_name, "python3.%d%c", &minor, &tail) == 1 && minor > best) {
            char v[16];
            snprintf(v, sizeof v, "3.%d", minor);
            if (has_stdlib(prefix, v)) best = minor;
        }
    }
    closedir(d);
    if (best >= 0) snprintf(mm, size, "3.%d", best);
}

/* libpython<mm> under a prefix, "" if none */
static void prefix_library(const char *prefix, const char *mm, char *out, size_t size)
{
    const char *dirs[] = {"lib", "lib/" MULTIARCH, "lib64"};
    const char *names[] = {"libpython%s.so.1.0", "libpython%s.so", "libpython%sm.so.1.0"};
    out[0] = '\0';
    for (size_t d = 0; d < sizeof dirs / sizeof *dirs; d++) {
        for (size_t n = 0; n < sizeof names / sizeof *names; n++) {
            char name[64], path[PATH_MAX];
            snprintf(name, sizeof name, names[n], mm);
            snprintf(path, sizeof path, "%s/%s/%s", prefix, dirs[d], name);
            if (is_file(path)) {
                copy(out, size, path);
                return;
            }
        }
    }
}

/* prefix of a libpython file: <prefix>/lib[64][/<multiarch>]/libpython... */
static void library_prefix(const char *library, char *out, size_t size)
{
    char real[PATH_MAX];
    if (!realpath(library, real)) copy(real, sizeof real, library);
    parent_dir(real);
    if (ends_with(real, "/" MULTIARCH)) parent_dir(real);
    if (ends_with(real, "/lib") || ends_with(real, "/lib64")) parent_dir(real);
    copy(out, size, real);
}

static void add_site(candidate_t *c, const char *dir)
{
    if (c->nsite < MAX_SITE && dir && dir[0]) copy(c->site[c->nsite++], PATH_MAX, dir);
}

/* A user's setting: a libpython file, a virtualenv or a Python prefix. 0 on success. */
static int candidate_from_setting(const char *value, candidate_t *c)
{
    char mm[32];
    memset(c->library, 0, sizeof c->library);
    c->home[0] = '\0';
    c->nsite = 0;
    if (is_file(value)) {
        copy(c->library, sizeof c->library, value);
        return 0;
    }
    if (!is_dir(value)) {
        report("     '%s' does not exist (expected a libpython3.X.so file, a Python prefix or a virtualenv)\n",
               value);
        return -1;
    }
    char cfg[PATH_MAX];
    snprintf(cfg, sizeof cfg, "%s/pyvenv.cfg", value);
    if (is_file(cfg)) { /* a virtualenv: base interpreter from pyvenv.cfg's "home" */
        FILE *f = fopen(cfg, "r");
        char line[PATH_MAX + 64], base[PATH_MAX] = "", version[64] = "";
        while (f && fgets(line, sizeof line, f)) {
            char *eq = strchr(line, '=');
            if (!eq) continue;
            *eq = '\0';
            char *key = line, *val = eq + 1;
            strip(key);
            strip(val);
            if (strcmp(key, "home") == 0) copy(base, sizeof base, val);
            else if (strcmp(key, "version") == 0 || strcmp(key, "version_info") == 0) major_minor(val, version, sizeof version);
        }
        if (f) fclose(f);
        if (!base[0]) {
            report("     virtualenv '%s': pyvenv.cfg has no 'home' line\n", value);
            return -1;
        }
        if (ends_with(base, "/bin")) parent_dir(base);
        copy(mm, sizeof mm, version);
        if (!mm[0]) prefix_version(base, mm, sizeof mm);
        copy(c->home, sizeof c->home, base);
        prefix_library(base, mm, c->library, sizeof c->library);
        char site[PATH_MAX];
        snprintf(site, sizeof site, "%s/lib/python%s/site-packages", value, mm);
        add_site(c, site);
        if (!c->library[0]) {
            report("     virtualenv '%s' (Python %s of %s): no libpython%s.so under %s/lib; that interpreter "
                   "is built without a shared library, use one built with --enable-shared\n",
                   value, mm, base, mm, base);
            return -1;
        }
        return 0;
    }
    /* a prefix */
    prefix_version(value, mm, sizeof mm);
    if (!mm[0]) {
        report("     '%s' is neither a virtualenv (no pyvenv.cfg) nor a Python prefix (no lib/python3.X/)\n", value);
        return -1;
    }
    copy(c->home, sizeof c->home, value);
    prefix_library(value, mm, c->library, sizeof c->library);
    if (!c->library[0]) {
        report("     prefix '%s' (Python %s): no libpython%s.so under lib/; that interpreter is built without "
               "a shared library\n", value, mm, mm);
        return -1;
    }
    return 0;
}

static void read_build_config(const char *resources, build_config_t *b)
{
    char path[PATH_MAX], line[PATH_MAX + 64];
    memset(b, 0, sizeof *b);
    snprintf(path, sizeof path, "%s/%s", resources, BUILD_FILE);
    FILE *f = fopen(path, "r");
    if (!f) return;
    b->present = 1;
    while (fgets(line, sizeof line, f)) {
        if (line[0] == '#') continue;
        char *eq = strchr(line, '=');
        if (!eq) continue;
        *eq = '\0';
        char *key = line, *val = eq + 1;
        strip(key);
        strip(val);
        if (strcmp(key, "library") == 0) copy(b->library, sizeof b->library, val);
        else if (strcmp(key, "home") == 0) copy(b->home, sizeof b->home, val);
        else if (strcmp(key, "version") == 0) copy(b->version, sizeof b->version, val);
        else if (strcmp(key, "site") == 0 && b->nsite < MAX_SITE) copy(b->site[b->nsite++], PATH_MAX, val);
        else if (strcmp(key, "require") == 0 && b->nrequire < MAX_REQUIRE && val[0])
            copy(b->require[b->nrequire++], sizeof b->require[0], val);
    }
    fclose(f);
}

/* first non-empty, non-comment line of resources/python-library.txt; relative to resources */
static int read_user_file(const char *resources, char *out, size_t size)
{
    char path[PATH_MAX], line[PATH_MAX];
    snprintf(path, sizeof path, "%s/%s", resources, USER_FILE);
    FILE *f = fopen(path, "r");
    out[0] = '\0';
    if (!f) return 0;
    while (fgets(line, sizeof line, f)) {
        strip(line);
        if (!line[0] || line[0] == '#') continue;
        if (line[0] == '/') copy(out, size, line);
        else snprintf(out, size, "%s/%s", resources, line);
        break;
    }
    fclose(f);
    return 1;
}

/* ---------------------------------------------------------------------------------- */
/* Python                                                                             */

static int resolve_python(void *h)
{
#define SYM(field, name)                                                   \
    do {                                                                   \
        *(void **)(&P.field) = dlsym(h, name);                             \
        if (!P.field) {                                                    \
            report("     symbol %s missing: not a Python 3 library\n", name); \
            return -1;                                                     \
        }                                                                  \
    } while (0)
    SYM(IsInitialized, "Py_IsInitialized");
    SYM(InitializeEx, "Py_InitializeEx");
    SYM(GetVersion, "Py_GetVersion");
    SYM(EvalSaveThread, "PyEval_SaveThread");
    SYM(GILStateEnsure, "PyGILState_Ensure");
    SYM(GILStateRelease, "PyGILState_Release");
    SYM(CompileString, "Py_CompileString");
    SYM(EvalCode, "PyEval_EvalCode");
    SYM(DictNew, "PyDict_New");
    SYM(DictSetItemString, "PyDict_SetItemString");
    SYM(DictGetItemString, "PyDict_GetItemString");
    SYM(EvalGetBuiltins, "PyEval_GetBuiltins");
    SYM(ListNew, "PyList_New");
    SYM(ListAppend, "PyList_Append");
    SYM(UnicodeDecodeFSDefault, "PyUnicode_DecodeFSDefault");
    SYM(UnicodeAsUTF8String, "PyUnicode_AsUTF8String");
    SYM(BytesAsString, "PyBytes_AsString");
    SYM(DecRef, "Py_DecRef");
    SYM(ErrPrint, "PyErr_Print");
    SYM(ErrClear, "PyErr_Clear");
#undef SYM
    return 0;
}

static const char *CHECK_CODE =
    "import sys, site\n"
    "for _d in _lic_site:\n"
    "    if _d not in sys.path:\n"
    "        site.addsitedir(_d)\n"
    "_lic_missing = []\n"
    "for _m in _lic_require:\n"
    "    try:\n"
    "        __import__(_m)\n"
    "    except Exception as _e:\n"
    "        _lic_missing.append('%s (%s: %s)' % (_m, type(_e).__name__, _e))\n"
    "_lic_result = '; '.join(_lic_missing)\n"
    "_lic_info = 'Python %s, prefix %s, sys.path = %r' % (sys.version.split()[0], sys.prefix, sys.path)\n";

static PyObj str_list(char (*items)[PATH_MAX], int n)
{
    PyObj list = P.ListNew(0);
    for (int i = 0; list && i < n; i++) {
        PyObj s = P.UnicodeDecodeFSDefault(items[i]);
        if (s) {
            P.ListAppend(list, s);
            P.DecRef(s);
        }
    }
    return list;
}

static void copy_pystr(PyObj globals, const char *name, char *out, size_t size)
{
    PyObj v = P.DictGetItemString(globals, name); /* borrowed */
    out[0] = '\0';
    if (!v) return;
    PyObj b = P.UnicodeAsUTF8String(v);
    if (b) {
        copy(out, size, P.BytesAsString(b));
        P.DecRef(b);
    } else {
        P.ErrClear();
    }
}

/* With the GIL held: add site dirs, import the required modules. 0 when all import. */
static int configure_interpreter(char (*site)[PATH_MAX], int nsite, const build_config_t *b, char *info, size_t isize)
{
    static char missing[4096];
    static char require[MAX_REQUIRE][PATH_MAX];
    int nrequire = 0, rc = -1;
    if (b->present) {
        for (int i = 0; i < b->nrequire; i++) copy(require[nrequire++], PATH_MAX, b->require[i]);
    } else {
        copy(require[nrequire++], PATH_MAX, "numpy");
    }
    info[0] = missing[0] = '\0';
    PyObj globals = P.DictNew();
    PyObj code = P.CompileString(CHECK_CODE, "<lic fmu loader>", 257 /* Py_file_input */);
    PyObj sites = str_list(site, nsite), reqs = str_list(require, nrequire);
    if (globals && code && sites && reqs) {
        P.DictSetItemString(globals, "__builtins__", P.EvalGetBuiltins());
        P.DictSetItemString(globals, "_lic_site", sites);
        P.DictSetItemString(globals, "_lic_require", reqs);
        PyObj result = P.EvalCode(code, globals, globals);
        if (result) {
            P.DecRef(result);
            copy_pystr(globals, "_lic_result", missing, sizeof missing);
            copy_pystr(globals, "_lic_info", info, isize);
            if (missing[0]) report("     started %s\n     but cannot import: %s\n", info, missing);
            else rc = 0;
        } else {
            report("     the interpreter could not run the start-up check (traceback on stderr)\n");
            P.ErrPrint();
        }
    } else {
        report("     the interpreter could not run the start-up check\n");
        P.ErrClear();
    }
    if (sites) P.DecRef(sites);
    if (reqs) P.DecRef(reqs);
    if (code) P.DecRef(code);
    if (globals) P.DecRef(globals);
    return rc;
}

/* 1: Python started and configured; 0: this candidate is unusable, try the next; -1: fatal */
static int try_candidate(candidate_t *c, const build_config_t *b, char *info, size_t isize)
{
    void *h = dlopen(c->library, RTLD_NOW | RTLD_GLOBAL);
    if (!h) {
        report("     dlopen failed: %s\n", dlerror());
        return 0;
    }
    if (resolve_python(h) != 0) {
        dlclose(h);
        return 0;
    }
    if (P.IsInitialized()) { /* someone started this very library already */
        int gil = P.GILStateEnsure();
        int rc = configure_interpreter(c->site, c->nsite, b, info, isize);
        P.GILStateRelease(gil);
        return rc == 0 ? 1 : -1;
    }
    char mm[32], home[PATH_MAX], path[PATH_MAX];
    major_minor(P.GetVersion(), mm, sizeof mm);
    if (c->home[0]) copy(home, sizeof home, c->home);
    else {
        Dl_info dl;
        if (dladdr((void *)P.GetVersion, &dl) && dl.dli_fname) copy(path, sizeof path, dl.dli_fname);
        else copy(path, sizeof path, c->library);
        library_prefix(path, home, sizeof home);
    }
    if (!has_stdlib(home, mm)) {
        report("     Python %s library loaded, but its standard library is not at %s/lib/python%s/ "
               "(not started: Python would abort the host)\n", mm, home, mm);
        dlclose(h);
        return 0;
    }
    /* start Python with PYTHONHOME = home, restore the host's environment afterwards */
    const char *old = getenv("PYTHONHOME");
    char *saved = old ? strdup(old) : NULL;
    setenv("PYTHONHOME", home, 1);
    P.InitializeEx(0); /* 0: leave the host's signal handlers alone */
    if (saved) {
        setenv("PYTHONHOME", saved, 1);
        free(saved);
    } else {
        unsetenv("PYTHONHOME");
    }
    if (!P.IsInitialized()) {
        report("     Py_InitializeEx failed for the Python %s at %s\n", mm, home);
        return -1;
    }
    int rc = configure_interpreter(c->site, c->nsite, b, info, isize);
    P.EvalSaveThread(); /* release the GIL: pythonfmu takes it with PyGILState_Ensure */
    return rc == 0 ? 1 : -1;
}

/* the interpreter already running in this process, if any */
static int existing_interpreter(const build_config_t *b, char *info, size_t isize)
{
    int (*is_init)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (!is_init || !is_init()) return 0;
    if (resolve_python(RTLD_DEFAULT) != 0) return -1;
    report("  0. the Python already running in this process\n");
    int gil = P.GILStateEnsure();
    int rc = configure_interpreter(NULL, 0, b, info, isize);
    P.GILStateRelease(gil);
    return rc == 0 ? 1 : -1;
}

static int start_python(const char *resources, char *info, size_t isize)
{
    build_config_t *b = calloc(1, sizeof *b);
    candidate_t *c = calloc(1, sizeof *c);
    int rc = 0;
    if (!b || !c) {
        report("  out of memory\n");
        free(b);
        free(c);
        return -1;
    }
    read_build_config(resources, b);
    rc = existing_interpreter(b, info, isize);
    if (rc != 0) goto done;

    /* 1. environment variable */
    const char *env = getenv(ENV_SETTING);
    if (env && env[0]) {
        report("  1. %s=%s\n", ENV_SETTING, env);
        c->origin = ENV_SETTING;
        rc = candidate_from_setting(env, c) == 0 ? try_candidate(c, b, info, isize) : 0;
        if (rc == 0) rc = -1; /* an explicit setting is never bypassed */
        goto done;
    }
    report("  1. %s: not set\n", ENV_SETTING);

    /* 2. file in the resources */
    char value[PATH_MAX];
    if (read_user_file(resources, value, sizeof value) && value[0]) {
        report("  2. %s/%s: %s\n", resources, USER_FILE, value);
        c->origin = USER_FILE;
        rc = candidate_from_setting(value, c) == 0 ? try_candidate(c, b, info, isize) : 0;
        if (rc == 0) rc = -1;
        goto done;
    }
    report("  2. %s/%s: not present\n", resources, USER_FILE);

    /* 3. the interpreter the FMU was built with */
    if (b->present && b->library[0]) {
        report("  3. build interpreter (%s/%s): %s\n", resources, BUILD_FILE, b->library);
        memset(c, 0, sizeof *c);
        c->origin = BUILD_FILE;
        copy(c->library, sizeof c->library, b->library);
        copy(c->home, sizeof c->home, b->home);
        for (int i = 0; i < b->nsite; i++) add_site(c, b->site[i]);
        rc = try_candidate(c, b, info, isize);
        if (rc != 0) goto done;
    } else {
        report("  3. build interpreter: %s\n", b->present ? "recorded without a shared library" : "not recorded");
    }

    /* 4. by name */
    char names[16][64];
    int nnames = 0;
    snprintf(names[nnames++], 64, "libpython3.so");
    if (b->version[0]) snprintf(names[nnames++], 64, "libpython%s.so.1.0", b->version);
    for (int minor = 14; minor >= 8; minor--) {
        char v[16];
        snprintf(v, sizeof v, "3.%d", minor);
        if (strcmp(v, b->version) != 0) snprintf(names[nnames++], 64, "libpython%s.so.1.0", v);
    }
    report("  4. by name:\n");
    for (int i = 0; i < nnames && rc == 0; i++) {
        memset(c, 0, sizeof *c);
        c->origin = "by name";
        copy(c->library, sizeof c->library, names[i]);
        report("     %s\n", names[i]);
        rc = try_candidate(c, b, info, isize);
    }
    if (rc == 0) rc = -1;
done:
    free(b);
    free(c);
    return rc;
}

static int load_pythonfmu(void)
{
    char dir[PATH_MAX], path[PATH_MAX];
    loader_dir(dir, sizeof dir);
    snprintf(path, sizeof path, "%s/%s", dir, LIC_PYTHONFMU_LIBRARY);
    void *h = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!h) {
        report("  pythonfmu's library %s could not be loaded: %s\n", path, dlerror());
        return -1;
    }
    g_pythonfmu = h;
#define LOAD(field)                                                       \
    do {                                                                  \
        *(void **)(&F.field) = dlsym(h, "fmi2" #field);                   \
        if (!F.field) {                                                   \
            report("  pythonfmu's library %s lacks fmi2%s\n", path, #field); \
            return -1;                                                    \
        }                                                                 \
    } while (0)
    LOAD(GetTypesPlatform); LOAD(GetVersion); LOAD(SetDebugLogging); LOAD(Instantiate);
    LOAD(FreeInstance); LOAD(SetupExperiment); LOAD(EnterInitializationMode);
    LOAD(ExitInitializationMode); LOAD(Terminate); LOAD(Reset); LOAD(GetReal); LOAD(GetInteger);
    LOAD(GetBoolean); LOAD(GetString); LOAD(SetReal); LOAD(SetInteger); LOAD(SetBoolean);
    LOAD(SetString); LOAD(GetFMUstate); LOAD(SetFMUstate); LOAD(FreeFMUstate);
    LOAD(SerializedFMUstateSize); LOAD(SerializeFMUstate); LOAD(DeSerializeFMUstate);
    LOAD(GetDirectionalDerivative); LOAD(SetRealInputDerivatives); LOAD(GetRealOutputDerivatives);
    LOAD(DoStep); LOAD(CancelStep); LOAD(GetStatus); LOAD(GetRealStatus); LOAD(GetIntegerStatus);
    LOAD(GetBooleanStatus); LOAD(GetStringStatus);
#undef LOAD
    return 0;
}

static const char *FIX_HINT =
    "How to fix: make a Python 3 with a shared library (libpython3.X.so) and the FMU's requirements "
    "available, e.g.\n"
    "  python3 -m venv /path/to/venv && /path/to/venv/bin/pip install -r requirements.txt  "
    "(requirements.txt is in the FMU's resources)\n"
    "then either set the environment variable " ENV_SETTING "=/path/to/venv (or a Python prefix, or "
    "the libpython3.X.so file itself) or write that path into resources/" USER_FILE
    " inside the FMU. See the README of the learning-impedance-control project, \"Using the FMUs in non-Python tools\".";

static void log_to_host(const fmi2CallbackFunctions *cb, fmi2String instance, fmi2Status status,
                        const char *category, const char *message)
{
    if (cb && cb->logger) cb->logger(cb->componentEnvironment, instance ? instance : "", status, category, "%s", message);
    else fprintf(stderr, "[%s] %s\n", instance ? instance : "", message);
}

/* ---------------------------------------------------------------------------------- */
/* FMI 2 functions                                                                    */

EXPORT const char *fmi2GetTypesPlatform(void) { return F.GetTypesPlatform ? F.GetTypesPlatform() : fmi2TypesPlatform; }

EXPORT const char *fmi2GetVersion(void) { return F.GetVersion ? F.GetVersion() : fmi2Version; }

/* ---------------------------------------------------------------------------------- */
/* Failed initialisations. pythonfmu 0.7 cannot return fmi2Error from
 * fmi2ExitInitializationMode (an exception becomes fmi2Fatal and crashes the host later), so
 * the slave validates without raising and reports a failure here, through
 * lic_loader_initialization_failed(instance name); the forwarded
 * fmi2ExitInitializationMode of that instance then returns fmi2Error. */
#define MAX_NAMES 256
static struct { fmi2Component c; char name[256]; int failed; } g_names[MAX_NAMES];

static void remember_instance(fmi2Component c, const char *name)
{
    for (int i = 0; i < MAX_NAMES; i++) {
        if (!g_names[i].c) {
            g_names[i].c = c;
            copy(g_names[i].name, sizeof g_names[i].name, name ? name : "");
            g_names[i].failed = 0;
            return;
        }
    }
}

static void forget_instance(fmi2Component c)
{
    for (int i = 0; i < MAX_NAMES; i++)
        if (g_names[i].c == c) g_names[i].c = NULL;
}

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                     fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn)
{
    static char info[8192];
    pthread_mutex_lock(&g_lock);
    int first = g_state == 0;
    if (first) {
        char resources[PATH_MAX];
        resources_dir(fmuResourceLocation, resources, sizeof resources);
        g_report_len = 0;
        g_report[0] = '\0';
        report("This FMU's binary is a loader that needs a Python 3 interpreter with the FMU's requirements "
               "(resources/requirements.txt). Looked for one, in order:\n");
        int rc = start_python(resources, info, sizeof info);
        if (rc == 1) rc = load_pythonfmu() == 0 ? 1 : -1;
        g_state = rc == 1 ? 1 : -1;
        if (g_state < 0) report("%s", FIX_HINT);
    } else if (g_state == 2) {  /* Python runs; pythonfmu was unloaded with the last instance */
        g_state = load_pythonfmu() == 0 ? 1 : -1;
    }
    int state = g_state;
    pthread_mutex_unlock(&g_lock);

    if (state < 0) {
        log_to_host(functions, instanceName, fmi2Error, "logStatusError", g_report);
        /* also on stderr, once: many hosts show FMU log messages only in a debug mode */
        if (first && functions && functions->logger)
            fprintf(stderr, "[%s] fmi2Instantiate failed: %s\n", instanceName ? instanceName : "", g_report);
        return NULL;
    }
    if (first && loggingOn && info[0]) {
        char msg[sizeof info + 64];
        snprintf(msg, sizeof msg, "Python FMU loader: using %s", info);
        log_to_host(functions, instanceName, fmi2OK, "logAll", msg);
    }
    fmi2Component instance = F.Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation,
                                           functions, visible, loggingOn);
    if (instance) {
        pthread_mutex_lock(&g_lock);
        g_instances++;
        remember_instance(instance, instanceName);
        pthread_mutex_unlock(&g_lock);
    }
    return instance;
}

EXPORT void lic_loader_initialization_failed(const char *instance_name)
{
    pthread_mutex_lock(&g_lock);
    for (int i = 0; i < MAX_NAMES; i++)
        if (g_names[i].c && instance_name && strcmp(g_names[i].name, instance_name) == 0)
            g_names[i].failed = 1;
    pthread_mutex_unlock(&g_lock);
}

EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    if (!F.ExitInitializationMode || !c) return fmi2Error;
    fmi2Status status = F.ExitInitializationMode(c);
    pthread_mutex_lock(&g_lock);
    for (int i = 0; i < MAX_NAMES; i++) {
        if (g_names[i].c == c && g_names[i].failed) {
            g_names[i].failed = 0;
            if (status < fmi2Error) status = fmi2Error;
        }
    }
    pthread_mutex_unlock(&g_lock);
    return status;
}

/* With the last instance freed, pythonfmu's library is unloaded, as a host that loaded it
 * directly would unload it with the FMU: its static objects hold Python objects and must be
 * destroyed while the interpreter still runs, not in the exit handlers after Python's
 * finalization (that corrupted the heap of Python hosts at exit). */
EXPORT void fmi2FreeInstance(fmi2Component c)
{
    if (!c || !F.FreeInstance) return;
    F.FreeInstance(c);
    pthread_mutex_lock(&g_lock);
    forget_instance(c);
    if (--g_instances == 0 && g_pythonfmu && g_state == 1) {
        dlclose(g_pythonfmu);
        g_pythonfmu = NULL;
        memset(&F, 0, sizeof F);
        g_state = 2;
    }
    pthread_mutex_unlock(&g_lock);
}

#define FORWARD(name, params, args)                     \
    EXPORT fmi2Status fmi2##name params                 \
    {                                                   \
        if (!F.name || !c) return fmi2Error;            \
        return F.name args;                             \
    }

/* getters also fill their outputs when there is no instance: hosts that ignore a NULL from
 * fmi2Instantiate (and the status) then read zeros and empty strings, not garbage */
#define FORWARD_GET(name, decl, assign)                                                   \
    EXPORT fmi2Status fmi2##name(fmi2Component c, const fmi2ValueReference vr[], size_t n, decl) \
    {                                                                                     \
        if (!F.name || !c) {                                                              \
            for (size_t i = 0; v && i < n; i++) assign;                                   \
            return fmi2Error;                                                             \
        }                                                                                 \
        return F.name(c, vr, n, v);                                                       \
    }

#define FORWARD_STATUS(name, type, zero)                                                  \
    EXPORT fmi2Status fmi2##name(fmi2Component c, const fmi2StatusKind s, type *v)        \
    {                                                                                     \
        if (!F.name || !c) {                                                              \
            if (v) *v = zero;                                                             \
            return fmi2Error;                                                             \
        }                                                                                 \
        return F.name(c, s, v);                                                           \
    }

FORWARD(SetDebugLogging, (fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]), (c, on, n, cat))
FORWARD(SetupExperiment, (fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start, fmi2Boolean stopDef, fmi2Real stop),
        (c, tolDef, tol, start, stopDef, stop))
FORWARD(EnterInitializationMode, (fmi2Component c), (c))
FORWARD(Terminate, (fmi2Component c), (c))
FORWARD(Reset, (fmi2Component c), (c))
FORWARD_GET(GetReal, fmi2Real v[], v[i] = 0.0)
FORWARD_GET(GetInteger, fmi2Integer v[], v[i] = 0)
FORWARD_GET(GetBoolean, fmi2Boolean v[], v[i] = fmi2False)
FORWARD_GET(GetString, fmi2String v[], v[i] = "")
FORWARD(SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]), (c, vr, n, v))
FORWARD(SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]), (c, vr, n, v))
FORWARD(SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]), (c, vr, n, v))
FORWARD(SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]), (c, vr, n, v))
EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    if (!F.GetFMUstate || !c) {
        if (s) *s = NULL;
        return fmi2Error;
    }
    return F.GetFMUstate(c, s);
}
FORWARD(SetFMUstate, (fmi2Component c, fmi2FMUstate s), (c, s))
FORWARD(FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))
FORWARD(SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *size), (c, s, size))
FORWARD(SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[], size_t size), (c, s, bytes, size))
FORWARD(DeSerializeFMUstate, (fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *s), (c, bytes, size, s))
FORWARD(GetDirectionalDerivative,
        (fmi2Component c, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[], size_t nz,
         const fmi2Real dv[], fmi2Real dz[]),
        (c, u, nu, z, nz, dv, dz))
FORWARD(SetRealInputDerivatives,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[], const fmi2Real v[]),
        (c, vr, n, order, v))
FORWARD(GetRealOutputDerivatives,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[], fmi2Real v[]),
        (c, vr, n, order, v))
FORWARD(DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior), (c, t, h, noSetPrior))
FORWARD(CancelStep, (fmi2Component c), (c))
FORWARD_STATUS(GetStatus, fmi2Status, fmi2Error)
FORWARD_STATUS(GetRealStatus, fmi2Real, 0.0)
FORWARD_STATUS(GetIntegerStatus, fmi2Integer, 0)
FORWARD_STATUS(GetBooleanStatus, fmi2Boolean, fmi2False)
FORWARD_STATUS(GetStringStatus, fmi2String, "")
