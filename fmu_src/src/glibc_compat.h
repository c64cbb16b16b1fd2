/* Force-included on x86-64 glibc (CMakeLists.txt): bind the libm functions whose default
 * symbol version is newer than GLIBC_2.17 to their original versions (same results; the newer
 * ones only drop the old SVID error handling or are faster), so the shipped binaries load on
 * glibc >= 2.17 (RHEL 7+, Ubuntu 14.04+, Debian 8+), not only on the build machine's. */
#ifndef DOBCBF_GLIBC_COMPAT_H
#define DOBCBF_GLIBC_COMPAT_H
#if defined(__GLIBC__) || defined(__linux__)
__asm__(".symver hypot,hypot@GLIBC_2.2.5");
__asm__(".symver exp,exp@GLIBC_2.2.5");
__asm__(".symver log,log@GLIBC_2.2.5");
__asm__(".symver pow,pow@GLIBC_2.2.5");
#endif
#endif
