// Included first by every audio source file: keep every floating-point rounding step as written.
// numpy never fuses a*b+c, and the float32/float64 emulation of librosa here (linspace, float32
// accumulation, histogram edges) relies on that, so FMA contraction is switched off. (GCC: the
// optimize pragma needs the -O level restated, or it drops the command line's -O3 passes.)
#pragma once

#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#elif defined(__GNUC__)
#if defined(__OPTIMIZE__)
#pragma GCC optimize("O3", "fp-contract=off")
#else
#pragma GCC optimize("fp-contract=off")
#endif
#endif
