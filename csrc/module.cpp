// The Python module `crl._C`. It holds no Python functions: importing it loads the shared
// library, whose static TORCH_LIBRARY_FRAGMENT / TORCH_LIBRARY_IMPL blocks register the ops
// as torch.ops.crl.* (the pytorch/extension-cpp recipe). CMakeLists.txt leaves this file
// out, so the libtorch build needs no Python.
#include <Python.h>

extern "C" {
PyObject* PyInit__C(void) {
  static struct PyModuleDef module_def = {
      PyModuleDef_HEAD_INIT,
      "_C",  // name
      "crl custom ops; import registers torch.ops.crl.*",
      -1,     // per-interpreter state size
      nullptr,  // methods
  };
  return PyModule_Create(&module_def);
}
}
