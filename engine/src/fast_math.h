// Branch-free elementary functions for the network kernels (SSE2 on x86-64, plain C++ elsewhere).
#pragma once

#include <cstdint>
#include <cstring>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif
#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define JOINTLAB_HAVE_AVX2_KERNELS 1
#endif

namespace jointlab::engine::fastmath {

namespace detail {
constexpr double kLog2e = 1.4426950408889634;
constexpr double kLn2Hi = 6.93147180369123816490e-01;
constexpr double kLn2Lo = 1.90821492927058770002e-10;
constexpr double kShift = 6755399441055744.0;  // 1.5 * 2^52: rounds to an integer in the low bits
constexpr double kC[13] = {1.0 / 479001600.0,
                           1.0 / 39916800.0,
                           1.0 / 3628800.0,
                           1.0 / 362880.0,
                           1.0 / 40320.0,
                           1.0 / 5040.0,
                           1.0 / 720.0,
                           1.0 / 120.0,
                           1.0 / 24.0,
                           1.0 / 6.0,
                           0.5,
                           1.0,
                           1.0};
constexpr double kClamp = 19.0;  // tanh(19) == 1 in double precision
}  // namespace detail

/// e^x for |x| <= 700, relative error below 2e-16 (Cody-Waite reduction, degree-12 Taylor).
inline double Exp(double x) {
  using namespace detail;
  const double t = x * kLog2e + kShift;
  const double n = t - kShift;
  const double r = (x - n * kLn2Hi) - n * kLn2Lo;  // |r| <= ln2/2
  double p = kC[0];
  for (int i = 1; i < 13; ++i) p = p * r + kC[i];
  uint64_t tb, sb;
  std::memcpy(&tb, &t, sizeof tb);
  std::memcpy(&sb, &kShift, sizeof sb);
  const uint64_t bits = (tb - sb + 1023u) << 52;
  double scale;
  std::memcpy(&scale, &bits, sizeof scale);
  return p * scale;
}

/// tanh(x), absolute error below 4e-16.
inline double Tanh(double x) {
  const double c =
      x < detail::kClamp ? (x > -detail::kClamp ? x : -detail::kClamp) : detail::kClamp;
  return 1.0 - 2.0 / (Exp(2.0 * c) + 1.0);
}

/// a[i] = tanh(a[i]) for i < n; the same values as Tanh().
inline void TanhInPlace(double* a, int n) {
  int i = 0;
#if defined(__SSE2__)
  using namespace detail;
  const __m128d lo = _mm_set1_pd(-kClamp), hi = _mm_set1_pd(kClamp), shift = _mm_set1_pd(kShift);
  const __m128i bias = _mm_set1_epi64x(1023), sbits = _mm_castpd_si128(shift);
  for (; i + 2 <= n; i += 2) {
    __m128d x = _mm_loadu_pd(a + i);
    x = _mm_min_pd(_mm_max_pd(x, lo), hi);
    x = _mm_add_pd(x, x);
    const __m128d t = _mm_add_pd(_mm_mul_pd(x, _mm_set1_pd(kLog2e)), shift);
    const __m128d nn = _mm_sub_pd(t, shift);
    const __m128d r = _mm_sub_pd(_mm_sub_pd(x, _mm_mul_pd(nn, _mm_set1_pd(kLn2Hi))),
                                 _mm_mul_pd(nn, _mm_set1_pd(kLn2Lo)));
    __m128d p = _mm_set1_pd(kC[0]);
    for (int k = 1; k < 13; ++k) p = _mm_add_pd(_mm_mul_pd(p, r), _mm_set1_pd(kC[k]));
    const __m128i bits =
        _mm_slli_epi64(_mm_add_epi64(_mm_sub_epi64(_mm_castpd_si128(t), sbits), bias), 52);
    const __m128d e = _mm_mul_pd(p, _mm_castsi128_pd(bits));
    const __m128d one = _mm_set1_pd(1.0);
    _mm_storeu_pd(a + i, _mm_sub_pd(one, _mm_div_pd(_mm_set1_pd(2.0), _mm_add_pd(e, one))));
  }
#endif
  for (; i < n; ++i) a[i] = Tanh(a[i]);
}

#if defined(JOINTLAB_HAVE_AVX2_KERNELS)
/// The same as TanhInPlace, four lanes at a time; call only where the CPU has AVX2 and FMA
/// (the results differ from TanhInPlace in the last bits, through fused multiply-adds).
__attribute__((target("avx2,fma"))) inline void TanhInPlaceAvx2(double* a, int n) {
  using namespace detail;
  int i = 0;
  const __m256d lo = _mm256_set1_pd(-kClamp), hi = _mm256_set1_pd(kClamp),
                shift = _mm256_set1_pd(kShift);
  const __m256i bias = _mm256_set1_epi64x(1023), sbits = _mm256_castpd_si256(shift);
  const __m256d one = _mm256_set1_pd(1.0), two = _mm256_set1_pd(2.0);
  for (; i + 4 <= n; i += 4) {
    __m256d x = _mm256_loadu_pd(a + i);
    x = _mm256_min_pd(_mm256_max_pd(x, lo), hi);
    x = _mm256_add_pd(x, x);
    const __m256d t = _mm256_fmadd_pd(x, _mm256_set1_pd(kLog2e), shift);
    const __m256d nn = _mm256_sub_pd(t, shift);
    const __m256d r = _mm256_fnmadd_pd(nn, _mm256_set1_pd(kLn2Lo),
                                       _mm256_fnmadd_pd(nn, _mm256_set1_pd(kLn2Hi), x));
    __m256d p = _mm256_set1_pd(kC[0]);
    for (int k = 1; k < 13; ++k) p = _mm256_fmadd_pd(p, r, _mm256_set1_pd(kC[k]));
    const __m256i bits = _mm256_slli_epi64(
        _mm256_add_epi64(_mm256_sub_epi64(_mm256_castpd_si256(t), sbits), bias), 52);
    const __m256d e = _mm256_mul_pd(p, _mm256_castsi256_pd(bits));
    _mm256_storeu_pd(a + i, _mm256_sub_pd(one, _mm256_div_pd(two, _mm256_add_pd(e, one))));
  }
  for (; i < n; ++i) a[i] = Tanh(a[i]);
}

/// Whether this CPU runs the AVX2 kernels (checked once).
inline bool HaveAvx2() {
  static const bool have = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return have;
}
#else
inline bool HaveAvx2() {
  return false;
}
inline void TanhInPlaceAvx2(double* a, int n) {
  TanhInPlace(a, n);
}
#endif

/// TanhInPlace in the instruction set of the kernel calling it.
template <bool kAvx2>
inline void TanhIn(double* a, int n) {
  if constexpr (kAvx2)
    TanhInPlaceAvx2(a, n);
  else
    TanhInPlace(a, n);
}

}  // namespace jointlab::engine::fastmath
