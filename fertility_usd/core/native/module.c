/* The compiled kernels of fertility_usd.core.native, loaded with ctypes (which releases the
 * GIL for the whole call, so the worker threads of core.threads run them side by side).
 *
 * Every kernel computes exactly what its numpy counterpart computes, operation for operation
 * (the build turns off contraction into FMA and fast math): the two give the same bits, and
 * the tests compare them. Each kernel has a file of its own; this one makes the library a
 * Python extension module too, so that setuptools builds and installs it as one. */
#include <Python.h>
#include <stdint.h>

/* raised whenever a kernel's signature or meaning changes: the loader refuses a stale build */
int64_t fu_abi_version(void) { return 2; }

#ifndef FU_SOURCE_HASH
#define FU_SOURCE_HASH ""
#endif
/* the sha256 of the sources this library was built from (setup.py): the loader compares it with
 * the sources beside it, so a checkout updated without a rebuild runs numpy instead of calling
 * kernels whose signatures changed */
const char *fu_source_hash(void) { return FU_SOURCE_HASH; }

static struct PyModuleDef kernels_module = {PyModuleDef_HEAD_INIT, "_kernels",
    "Compiled kernels of fertility_usd (called through ctypes: see fertility_usd.core.native).", -1, NULL};

PyMODINIT_FUNC PyInit__kernels(void) { return PyModule_Create(&kernels_module); }
