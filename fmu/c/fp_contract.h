/* Results must not depend on fused multiply-add. crtube's build passes -ffp-contract=off (and
 * sources/buildDescription.xml asks the same of other tools); these pragmas keep that promise when
 * another tool (fmpy's CMake source build) compiles sources/ without the flag. Include it after the
 * other headers, before the first function: the pragmas apply to the functions that follow. */
#ifndef CRTUBE_FP_CONTRACT_H
#define CRTUBE_FP_CONTRACT_H

#if defined(__clang__)
#pragma clang fp contract(off)
#elif defined(__GNUC__)
#pragma GCC optimize("fp-contract=off")
#endif

#endif
