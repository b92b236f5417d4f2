// The hot loops (the denoiser's sums, the neighbour search's passes) are
// written over fixed blocks of lanes so that they vectorise; this attribute
// compiles a function for AVX-512 (16 lanes a vector), AVX2 with FMA (8) and
// the baseline, and picks one at load time for the CPU it runs on.
#pragma once

#define HAZMAP_SIMD_CLONES \
  __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
