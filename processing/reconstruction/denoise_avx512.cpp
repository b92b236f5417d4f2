#include <immintrin.h>

#include "processing/reconstruction/denoise_kernels.h"

namespace hazmap::reconstruction::detail {

HAZMAP_AVX512_BEGIN
// The same with AVX-512's compress, which writes a block's kept points in one
// instruction per array: the scalar copy cost more than the candidates it
// spared the sums. The last block of a run reads past it (the index's arrays
// and w are padded), its lanes there masked off.
HAZMAP_AVX512 size_t FilterInBoxAvx512(const spatial::CellIndex& bricks, const float* w,
                                       const RunsAround& around, const Vector3f& lo,
                                       const Vector3f& hi, float* ox, float* oy, float* oz,
                                       float* ow) {
  static_assert(spatial::CellIndex::kRunPadding >= kLanes);
  const __m512 lx = _mm512_set1_ps(lo.x()), ly = _mm512_set1_ps(lo.y()),
               lz = _mm512_set1_ps(lo.z()), hx = _mm512_set1_ps(hi.x()),
               hy = _mm512_set1_ps(hi.y()), hz = _mm512_set1_ps(hi.z());
  size_t n = 0;
  for (int r = 0; r < around.count; ++r) {
    const uint32_t first = around.first[r], len = around.last[r] - first;
    for (uint32_t j = 0; j < len; j += kLanes) {
      const size_t s = first + j;
      const __m512 vx = _mm512_loadu_ps(bricks.x() + s), vy = _mm512_loadu_ps(bricks.y() + s),
                   vz = _mm512_loadu_ps(bricks.z() + s);
      __mmask16 in = len - j >= kLanes ? __mmask16(0xFFFF) : __mmask16((1u << (len - j)) - 1);
      in = _mm512_mask_cmp_ps_mask(in, vx, lx, _CMP_GE_OQ);
      in = _mm512_mask_cmp_ps_mask(in, vx, hx, _CMP_LE_OQ);
      in = _mm512_mask_cmp_ps_mask(in, vy, ly, _CMP_GE_OQ);
      in = _mm512_mask_cmp_ps_mask(in, vy, hy, _CMP_LE_OQ);
      in = _mm512_mask_cmp_ps_mask(in, vz, lz, _CMP_GE_OQ);
      in = _mm512_mask_cmp_ps_mask(in, vz, hz, _CMP_LE_OQ);
      // n at most the points read so far: the 16 written stay within the room.
      _mm512_storeu_ps(ox + n, _mm512_maskz_compress_ps(in, vx));
      _mm512_storeu_ps(oy + n, _mm512_maskz_compress_ps(in, vy));
      _mm512_storeu_ps(oz + n, _mm512_maskz_compress_ps(in, vz));
      _mm512_storeu_ps(ow + n, _mm512_maskz_compress_ps(in, _mm512_loadu_ps(w + s)));
      n += size_t(_mm_popcnt_u32(in));
    }
  }
  return n;
}
HAZMAP_AVX512_END

HAZMAP_AVX512_BEGIN
// The same sums in AVX-512 instructions the vectoriser does not choose, in
// 30 where it took 47 a block: the window test by the largest of the offsets'
// magnitudes (vrangeps), 2^x by vscalefps, the offsets scaled so that their
// squared length is the exponent of 2. Totals in float, by halving.
template <bool kDerivatives>
HAZMAP_AVX512 void TotalsOverWindowAvx512(const Near& n, const Vector3f& p, const Kernel& k,
                                          double (&t)[10]) {
  constexpr int kSums = kDerivatives ? 10 : 1;
  constexpr int kMaxAbsNoSign = 0x0B;  // vrangeps: the larger magnitude, its sign cleared
  // 2^f for |f| <= 1/2 to 3.5e-6 relative: interpolation at Chebyshev nodes.
  const __m512 c1 = _mm512_set1_ps(0.693121045f), c2 = _mm512_set1_ps(0.240223490f),
               c3 = _mm512_set1_ps(0.0559219758f), c4 = _mm512_set1_ps(0.00966636852f),
               one = _mm512_set1_ps(1.0f);
  const __m512 scale = _mm512_set1_ps(k.log2_scale), half = _mm512_set1_ps(k.half_m * k.log2_scale);
  const __m512 px = _mm512_set1_ps(p.x() * k.log2_scale), py = _mm512_set1_ps(p.y() * k.log2_scale),
               pz = _mm512_set1_ps(p.z() * k.log2_scale);
  // The sums start from the first block's terms: zeroing them beforehand
  // was a string store, 5 % of this function's time.
  __m512 acc[10];
  auto block = [&](size_t j, auto first) HAZMAP_AVX512 {
    const __m512 dx = _mm512_fmsub_ps(_mm512_loadu_ps(n.x.data() + j), scale, px),
                 dy = _mm512_fmsub_ps(_mm512_loadu_ps(n.y.data() + j), scale, py),
                 dz = _mm512_fmsub_ps(_mm512_loadu_ps(n.z.data() + j), scale, pz);
    const __mmask16 in = _mm512_cmp_ps_mask(
        _mm512_range_ps(_mm512_range_ps(dx, dy, kMaxAbsNoSign), dz, kMaxAbsNoSign), half,
        _CMP_LE_OQ);
    // x = -|d|^2 = whole + f; e = w 2^f 2^whole, 0 where it underflows.
    __m512 x = _mm512_fnmsub_ps(dy, dy, _mm512_mul_ps(dx, dx));
    x = _mm512_fnmadd_ps(dz, dz, x);
    const __m512 whole =
        _mm512_mask_roundscale_ps(x, 0xFFFF, x, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
    const __m512 f = _mm512_sub_ps(x, whole);
    __m512 e = _mm512_fmadd_ps(c4, f, c3);
    e = _mm512_fmadd_ps(e, f, c2);
    e = _mm512_fmadd_ps(e, f, c1);
    e = _mm512_fmadd_ps(e, f, one);
    e = _mm512_maskz_mul_ps(in, _mm512_mask_scalef_ps(e, 0xFFFF, e, whole),
                            _mm512_loadu_ps(n.w.data() + j));
    auto add = [&](int i, __m512 v) HAZMAP_AVX512 {
      if constexpr (decltype(first)::value)
        acc[i] = v;
      else
        acc[i] = _mm512_add_ps(acc[i], v);
    };
    auto add_product = [&](int i, __m512 a, __m512 b) HAZMAP_AVX512 {
      if constexpr (decltype(first)::value)
        acc[i] = _mm512_mul_ps(a, b);
      else
        acc[i] = _mm512_fmadd_ps(a, b, acc[i]);
    };
    add(0, e);
    if constexpr (kDerivatives) {
      const __m512 ex = _mm512_mul_ps(e, dx), ey = _mm512_mul_ps(e, dy), ez = _mm512_mul_ps(e, dz);
      add(1, ex), add(2, ey), add(3, ez);
      add_product(4, ex, dx), add_product(5, ex, dy), add_product(6, ex, dz);
      add_product(7, ey, dy), add_product(8, ey, dz), add_product(9, ez, dz);
    }
  };
  if (n.size == 0) {
    std::fill(t, t + kSums, 0.0);
    return;
  }
  block(0, std::true_type{});
  for (size_t j = kLanes; j < n.size; j += kLanes) block(j, std::false_type{});
  // Back to metres: the first moments divided by the scale, the second by its square.
  const double inv = 1.0 / double(k.log2_scale),
               unscale[10] = {1,         inv,       inv,       inv,       inv * inv,
                              inv * inv, inv * inv, inv * inv, inv * inv, inv * inv};
  if constexpr (!kDerivatives) {
    // The density's total by the same halving as below, to the same float:
    // a point's density does not depend on whether its field was summed.
    const __m512 a = acc[0];
    __m128 v = _mm_add_ps(_mm_add_ps(_mm512_extractf32x4_ps(a, 0), _mm512_extractf32x4_ps(a, 2)),
                          _mm_add_ps(_mm512_extractf32x4_ps(a, 1), _mm512_extractf32x4_ps(a, 3)));
    v = _mm_add_ps(v, _mm_permute_ps(v, 0x4E));
    v = _mm_add_ps(v, _mm_permute_ps(v, 0xB1));
    t[0] = double(_mm_cvtss_f32(v));
    return;
  }
  // Ten lane totals by halving: pairs of sums side by side in 8 lanes each,
  // then fours in 4 lanes each, then within each group of 4.
  __m512 pairs[5];
  for (int a = 0; a < 5; ++a) {
    const __m512 u = acc[2 * a], v = acc[2 * a + 1];
    pairs[a] = _mm512_add_ps(_mm512_mask_shuffle_f32x4(u, 0xFFFF, u, v, 0x44),
                             _mm512_mask_shuffle_f32x4(u, 0xFFFF, u, v, 0xEE));
  }
  const __m512 zero = _mm512_setzero_ps();
  __m512 fours[3];
  for (int a = 0; a < 3; ++a) {
    const __m512 u = pairs[2 * a], v = a < 2 ? pairs[2 * a + 1] : zero;
    fours[a] = _mm512_add_ps(_mm512_mask_shuffle_f32x4(u, 0xFFFF, u, v, 0x88),
                             _mm512_mask_shuffle_f32x4(u, 0xFFFF, u, v, 0xDD));
  }
  alignas(64) float out[3][kLanes];
  for (int a = 0; a < 3; ++a) {
    __m512 v = fours[a];
    v = _mm512_add_ps(v, _mm512_permute_ps(v, 0x4E));  // lanes (2, 3, 0, 1) of each four
    v = _mm512_add_ps(v, _mm512_permute_ps(v, 0xB1));  // (1, 0, 3, 2)
    _mm512_store_ps(out[a], v);
  }
  // Quarter q of fours[a] holds sum 4a + q.
  for (int i = 0; i < 10; ++i) t[i] = double(out[i / 4][4 * (i % 4)]) * unscale[i];
}

template void TotalsOverWindowAvx512<true>(const Near&, const Vector3f&, const Kernel&,
                                           double (&)[10]);
template void TotalsOverWindowAvx512<false>(const Near&, const Vector3f&, const Kernel&,
                                            double (&)[10]);
HAZMAP_AVX512_END

HAZMAP_AVX512_BEGIN
static HAZMAP_AVX512 inline __mmask8 Less(__m512d u, __m512d v) {
  return _mm512_cmp_pd_mask(u, v, _CMP_LT_OQ);
}
static HAZMAP_AVX512 inline void Cross(const __m512d* u, const __m512d* v, __m512d* w) {
  w[0] = u[1] * v[2] - u[2] * v[1], w[1] = u[2] * v[0] - u[0] * v[2];
  w[2] = u[0] * v[1] - u[1] * v[0];
}
static HAZMAP_AVX512 inline __m512d Norm2(const __m512d* w) {
  return w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
}

// The same in AVX-512 intrinsics, the batch's points 8 to a vector: the
// vectoriser left the function above scalar. The two vectors' Newton steps
// interleave, each waiting on its division while the other's runs.
HAZMAP_AVX512 void RidgeDirectionsAvx512(const FieldBatch& in, double ratio,
                                         float (&dir)[3][FieldBatch::kSize]) {
  constexpr int H = FieldBatch::kSize / 8;
  static_assert(H * 8 == FieldBatch::kSize);
  const __m512d zero = _mm512_setzero_pd();
  __m512d a[H], d[H], f[H], b[H], e[H], c[H], c2[H], c1[H], c0[H], scale[H], l[H];
  __mmask8 valid[H], active[H];
  for (int h = 0; h < H; ++h) {
    a[h] = _mm512_loadu_pd(in.h[0] + 8 * h), d[h] = _mm512_loadu_pd(in.h[1] + 8 * h);
    f[h] = _mm512_loadu_pd(in.h[2] + 8 * h), b[h] = _mm512_loadu_pd(in.h[3] + 8 * h);
    e[h] = _mm512_loadu_pd(in.h[4] + 8 * h), c[h] = _mm512_loadu_pd(in.h[5] + 8 * h);
    c2[h] = a[h] + b[h] + c[h];
    c1[h] = a[h] * b[h] + a[h] * c[h] + b[h] * c[h] - d[h] * d[h] - e[h] * e[h] - f[h] * f[h];
    c0[h] = a[h] * (b[h] * c[h] - e[h] * e[h]) - d[h] * (d[h] * c[h] - e[h] * f[h]) +
            f[h] * (d[h] * e[h] - b[h] * f[h]);
    scale[h] = _mm512_abs_pd(a[h]) + _mm512_abs_pd(b[h]) + _mm512_abs_pd(c[h]) +
               _mm512_abs_pd(d[h]) + _mm512_abs_pd(e[h]) + _mm512_abs_pd(f[h]);
    const __m512d m = c2[h] / 3;
    const __m512d spread = (a[h] - m) * (a[h] - m) + (b[h] - m) * (b[h] - m) +
                           (c[h] - m) * (c[h] - m) + 2 * (d[h] * d[h] + e[h] * e[h] + f[h] * f[h]);
    l[h] = m - _mm512_sqrt_pd(2.0 / 3.0 * spread);
    const int lanes = std::clamp(in.size - 8 * h, 0, 8);
    valid[h] = __mmask8((1u << lanes) - 1) & Less(zero, scale[h]) &
               _mm512_cmp_pd_mask(scale[h], _mm512_set1_pd(1e300), _CMP_LE_OQ);
    active[h] = valid[h];
  }
  for (int it = 0; it < 64; ++it) {
    unsigned any = 0;
    for (int h = 0; h < H; ++h) {
      const __m512d p = ((l[h] - c2[h]) * l[h] + c1[h]) * l[h] - c0[h],
                    dp = (3 * l[h] - 2 * c2[h]) * l[h] + c1[h];
      const __mmask8 go = active[h] & Less(p, zero) & Less(zero, dp);
      const __m512d step = _mm512_maskz_div_pd(go, p, dp);
      l[h] = l[h] - step;
      active[h] = go & Less(1e-13 * scale[h], -step);
      any |= active[h];
    }
    if (!any) break;
  }
  for (int h = 0; h < H; ++h) {
    const __m512d beta = l[h] - c2[h], gamma = c1[h] + l[h] * beta;
    const __m512d l1 = 0.5 * (-beta - _mm512_sqrt_pd(_mm512_max_pd(zero, beta * beta - 4 * gamma)));
    const __mmask8 ridge = valid[h] & Less(l[h], zero) & Less(ratio * _mm512_abs_pd(l1), -l[h]);
    const __m512d r0[3] = {a[h] - l[h], d[h], f[h]}, r1[3] = {d[h], b[h] - l[h], e[h]},
                  r2[3] = {f[h], e[h], c[h] - l[h]};
    __m512d x01[3], x02[3], x12[3];
    Cross(r0, r1, x01), Cross(r0, r2, x02), Cross(r1, r2, x12);
    const __m512d n01 = Norm2(x01), n02 = Norm2(x02), n12 = Norm2(x12);
    const __mmask8 use02 = Less(n01, n02), use12 = Less(_mm512_max_pd(n01, n02), n12);
    __m512d n[3];
    for (int k = 0; k < 3; ++k)
      n[k] = _mm512_mask_blend_pd(use12, _mm512_mask_blend_pd(use02, x01[k], x02[k]), x12[k]);
    const __m512d best = _mm512_mask_blend_pd(use12, _mm512_mask_blend_pd(use02, n01, n02), n12);
    const __mmask8 positive = Less(zero, best);
    const __m512d along =
        (n[0] * _mm512_loadu_pd(in.g[0] + 8 * h) + n[1] * _mm512_loadu_pd(in.g[1] + 8 * h) +
         n[2] * _mm512_loadu_pd(in.g[2] + 8 * h)) /
        _mm512_mask_blend_pd(positive, _mm512_set1_pd(1), best);
    __m512d v[3];
    for (int k = 0; k < 3; ++k) v[k] = n[k] * along;
    const __m512d length = _mm512_sqrt_pd(Norm2(v));
    const __mmask8 move = ridge & positive & Less(_mm512_set1_pd(1e-12), length);
    for (int k = 0; k < 3; ++k)
      _mm256_storeu_ps(dir[k] + 8 * h, _mm512_cvtpd_ps(_mm512_maskz_div_pd(move, v[k], length)));
  }
}

HAZMAP_AVX512_END

HAZMAP_AVX512_BEGIN
// e^x (x >= -700) to 3e-13 relative: x = k ln 2 + r, |r| <=
// ln 2 / 2, e^r by its Taylor series to r^10.
static HAZMAP_AVX512 inline __m512d ExpAvx512(__m512d x) {
  const __m512d k = _mm512_roundscale_pd(_mm512_mul_pd(x, _mm512_set1_pd(1.4426950408889634)),
                                         _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  __m512d r = _mm512_fnmadd_pd(k, _mm512_set1_pd(0.693147180369123816490), x);
  r = _mm512_fnmadd_pd(k, _mm512_set1_pd(1.90821492927058770002e-10), r);
  __m512d e = _mm512_set1_pd(1.0 / 3628800);
  constexpr double kInverseFactorials[10] = {1.0 / 362880, 1.0 / 40320, 1.0 / 5040, 1.0 / 720,
                                             1.0 / 120,    1.0 / 24,    1.0 / 6,    0.5,
                                             1.0,          1.0};
  for (double c : kInverseFactorials) e = _mm512_fmadd_pd(e, r, _mm512_set1_pd(c));
  return _mm512_scalef_pd(e, k);
}

// The same, 8 paths in the lanes of a vector, in log-density: whether the
// density still rises is whether its exponent does; the exponential gives
// the density for the step and the target.
HAZMAP_AVX512 void ClimbAvx512(const PathModel* path, const float* rho0, const Climber* climbers,
                               size_t n, const ClimbRule& rule, double* t_out) {
  const __m512d target = _mm512_set1_pd(rule.target_rho), inv_peak = _mm512_set1_pd(rule.inv_peak),
                scale = _mm512_set1_pd(rule.step_scale_m),
                max_step = _mm512_set1_pd(rule.max_step_m),
                max_shift = _mm512_set1_pd(rule.max_shift_m), floor = _mm512_set1_pd(1e-3);
  for (size_t i0 = 0; i0 < n; i0 += 8) {
    const int lanes = int(std::min<size_t>(8, n - i0));
    alignas(64) double slope[8] = {}, half_curv[8] = {}, start[8] = {};
    for (int l = 0; l < lanes; ++l) {
      const uint32_t q = climbers[i0 + l].first;
      slope[l] = path[q].slope, half_curv[l] = 0.5 * path[q].curv, start[l] = rho0[q];
    }
    const __m512d vs = _mm512_load_pd(slope), vc = _mm512_load_pd(half_curv),
                  r0 = _mm512_load_pd(start);
    __m512d t = _mm512_setzero_pd(), x = _mm512_setzero_pd();  // x: log(rho / rho0)
    __mmask8 active = __mmask8((1u << lanes) - 1);
    for (int it = 0; it < rule.max_steps && active; ++it) {
      const __m512d rho = _mm512_mul_pd(r0, ExpAvx512(x));
      active = _mm512_mask_cmp_pd_mask(active, rho, target, _CMP_LT_OQ);
      const __m512d step = _mm512_min_pd(
          max_step, _mm512_div_pd(scale, _mm512_max_pd(_mm512_mul_pd(rho, inv_peak), floor)));
      const __m512d next = _mm512_add_pd(t, step);
      active = _mm512_mask_cmp_pd_mask(active, next, max_shift, _CMP_LE_OQ);
      const __m512d x_next = _mm512_mul_pd(next, _mm512_fmadd_pd(vc, next, vs));
      active = _mm512_mask_cmp_pd_mask(active, x_next, x, _CMP_GT_OQ);  // else past the ridge
      t = _mm512_mask_mov_pd(t, active, next), x = _mm512_mask_mov_pd(x, active, x_next);
    }
    alignas(64) double out[8];
    _mm512_store_pd(out, t);
    std::copy(out, out + lanes, t_out + i0);
  }
}
HAZMAP_AVX512_END

}  // namespace hazmap::reconstruction::detail
