// The hot loops (the denoiser's sums, the neighbour search's passes) are
// written over fixed blocks of lanes so that they vectorise; this attribute
// compiles a function for AVX-512 (16 lanes a vector), AVX2 with FMA (8) and
// the baseline, and picks one at load time for the CPU it runs on.
#pragma once

#include <atomic>

#define HAZMAP_SIMD_CLONES \
  __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))

// Functions written in AVX-512 intrinsics, for what the vectoriser does not
// find; callers choose them at run time, where UseAvx512().
#define HAZMAP_AVX512 __attribute__((target("avx512f,avx512dq,popcnt")))

namespace hazmap {

// Tests switch the AVX-512 forms off to check the others on the same CPU.
inline std::atomic<bool>& Avx512Allowed() {
  static std::atomic<bool> allowed{true};
  return allowed;
}

// The CPU has AVX-512 F and DQ, and the forms are allowed.
inline bool UseAvx512() {
  static const bool has = [] {
    __builtin_cpu_init();
    return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq");
  }();
  return has && Avx512Allowed().load(std::memory_order_relaxed);
}

}  // namespace hazmap

// Around them: GCC 12's intrinsics start from an undefined vector (`__Y =
// __Y`), which its -Wuninitialized reports once inlined (GCC bug 105593).
#if defined(__GNUC__) && !defined(__clang__)
#define HAZMAP_AVX512_BEGIN                                                            \
  _Pragma("GCC diagnostic push") _Pragma("GCC diagnostic ignored \"-Wuninitialized\"") \
      _Pragma("GCC diagnostic ignored \"-Wmaybe-uninitialized\"")
#define HAZMAP_AVX512_END _Pragma("GCC diagnostic pop")
#else
#define HAZMAP_AVX512_BEGIN
#define HAZMAP_AVX512_END
#endif
