// SQ_VECTORIZED: compile a hot loop twice, for AVX2 and for the baseline ISA, and pick
// one at load time (GCC's target_clones through an ifunc). Elsewhere than x86-64 (the
// MPSoC's ARM cores) the compiler's own vectorization for the target is used.
#pragma once

#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define SQ_VECTORIZED __attribute__((target_clones("avx2", "default")))
#else
#define SQ_VECTORIZED
#endif
