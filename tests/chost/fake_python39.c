/* A stand-in libpython that reports CPython 3.9 (tests of the FMU loader's version check). */
const char *Py_GetVersion(void) { return "3.9.18 (fake, for the loader's version check)"; }
void Py_InitializeEx(int signals) { (void)signals; }
int Py_IsInitialized(void) { return 0; }
