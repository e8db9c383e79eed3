/*
 * python_runtime.h -- the FMI-version-independent half of the FMUs' native layer.
 *
 * python_runtime.c finds and starts a CPython (or takes the one running in the process),
 * resolves the part of Python's C API the layer uses with dlsym (no Python headers, any
 * Python 3), compiles the layer's Python helper (bridge.py, built into this library) and
 * offers the helpers every FMI function needs: taking the GIL, calling a Python method,
 * describing an exception, reading a slave's log queue. fmi2_functions.c builds the FMI 2
 * functions on it; an FMI 3 variant would add fmi3_functions.c on the same runtime.
 */
#ifndef LIC_PYTHON_RUNTIME_H
#define LIC_PYTHON_RUNTIME_H

#include <stddef.h>

#include <wchar.h>

typedef void *PyObj;
typedef ptrdiff_t lic_ssize_t;

/* Python's C API, resolved with dlsym (PyObject* as void*) */
typedef struct {
    int (*IsInitialized)(void);
    void (*InitializeEx)(int);
    void (*SetProgramName)(const wchar_t *);          /* optional (deprecated since 3.11) */
    wchar_t *(*DecodeLocale)(const char *, size_t *); /* optional */
    const char *(*GetVersion)(void);
    void *(*EvalSaveThread)(void);
    int (*GILStateEnsure)(void);
    void (*GILStateRelease)(int);
    void *(*GILStateGetThisThreadState)(void);
    PyObj (*CompileString)(const char *, const char *, int);
    PyObj (*EvalCode)(PyObj, PyObj, PyObj);
    PyObj (*DictNew)(void);
    int (*DictSetItemString)(PyObj, const char *, PyObj);
    PyObj (*DictGetItemString)(PyObj, const char *);
    PyObj (*EvalGetBuiltins)(void);
    PyObj (*ListNew)(lic_ssize_t);
    int (*ListAppend)(PyObj, PyObj);
    lic_ssize_t (*ListSize)(PyObj);
    PyObj (*ListGetItem)(PyObj, lic_ssize_t);
    int (*ListSetItem)(PyObj, lic_ssize_t, PyObj);
    int (*ListSetSlice)(PyObj, lic_ssize_t, lic_ssize_t, PyObj);
    PyObj (*TupleNew)(lic_ssize_t);
    int (*TupleSetItem)(PyObj, lic_ssize_t, PyObj);
    PyObj (*TupleGetItem)(PyObj, lic_ssize_t);
    lic_ssize_t (*TupleSize)(PyObj);
    lic_ssize_t (*SequenceSize)(PyObj);
    PyObj (*SequenceGetItem)(PyObj, lic_ssize_t);
    PyObj (*LongFromLong)(long);
    PyObj (*LongFromUnsignedLong)(unsigned long);
    long (*LongAsLong)(PyObj);
    void *(*LongAsVoidPtr)(PyObj);
    PyObj (*FloatFromDouble)(double);
    double (*FloatAsDouble)(PyObj);
    PyObj (*BoolFromLong)(long);
    int (*ObjectIsTrue)(PyObj);
    PyObj (*ObjectGetAttrString)(PyObj, const char *);
    PyObj (*ObjectCall)(PyObj, PyObj, PyObj);
    PyObj (*UnicodeDecodeFSDefault)(const char *);
    PyObj (*UnicodeDecodeUTF8)(const char *, lic_ssize_t, const char *);
    PyObj (*UnicodeFromString)(const char *);
    PyObj (*UnicodeAsUTF8String)(PyObj);
    PyObj (*UnicodeAsEncodedString)(PyObj, const char *, const char *);
    char *(*BytesAsString)(PyObj);
    lic_ssize_t (*BytesSize)(PyObj);
    PyObj (*BytesFromStringAndSize)(const char *, lic_ssize_t);
    void (*IncRef)(PyObj);
    void (*DecRef)(PyObj);
    PyObj (*ErrOccurred)(void);
    void (*ErrFetch)(PyObj *, PyObj *, PyObj *);
    void (*ErrNormalizeException)(PyObj *, PyObj *, PyObj *);
    void (*ErrPrint)(void);
    void (*ErrClear)(void);
    PyObj None, True, False;
} lic_python_api;

extern lic_python_api lic_py;

/* --- starting -------------------------------------------------------------------------- */

/* Make Python ready for the FMU whose resources folder is `resources` (once per process for
 * the interpreter, once per library for the layer's helper). 0 when ready; otherwise -1 and
 * `lic_python_report()` says what was tried and how to fix it. `info` receives a line that
 * describes the interpreter (for the host's log when logging is on). Thread-safe. */
int lic_python_ready(const char *resources, const char **info);
const char *lic_python_report(void);

/* 1 when the process was running Python before the FMU (fmpy, ecospy, libcosimpy): its
 * host shows the FMU's log; 0 in a C/C++ host, where the layer started Python */
int lic_in_python_host(void);

/* resources folder from an fmuResourceLocation URI (percent-decoded), else the folder
 * binaries/<platform>/../../resources beside this library */
void lic_resources_dir(const char *uri, char *out, size_t size);

/* --- calling Python (GIL held unless said otherwise) ----------------------------------- */

typedef struct { int state; } lic_gil_t;
lic_gil_t lic_gil_enter(void);          /* take the GIL from any thread, GIL not held */
void lic_gil_leave(lic_gil_t gil);

PyObj lic_bridge(const char *name);     /* a function of bridge.py (borrowed), or NULL */
PyObj lic_call_method(PyObj object, const char *name, PyObj args); /* new ref or NULL */

/* The pending Python exception as text ("ValueError: ...", with the traceback when
 * `debug`), written into `out`; the exception is cleared. */
void lic_describe_exception(char *out, size_t size, int debug);

/* UTF-8 of a str (surrogates escaped) into `out`; "" on failure (error cleared). */
void lic_copy_text(PyObj text, char *out, size_t size);

/* The pythonfmu status an FMI call answers for a method's result: Python's True or None
 * -> 0 (OK); False -> `if_false`; an object with an integer attribute `fmi2_status`
 * (fmu_common.protocol) -> that status, clipped to 0..3; anything else -> 0. */
int lic_result_status(PyObj result, int if_false);

#endif /* LIC_PYTHON_RUNTIME_H */
