//! One-sided power spectrum of a uniformly sampled signal (the wind speed of Figure 7b), through our
//! own FFT: iterative radix-2 for power-of-two lengths, Bluestein's chirp-z for any other length so
//! the bins fall exactly on k·fs/N and Parseval holds without padding.

use std::f64::consts::PI;
use std::ops::{Add, Mul, Sub};

/// A complex number, just enough for the FFT.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Complex {
    pub re: f64,
    pub im: f64,
}

impl Complex {
    pub const fn new(re: f64, im: f64) -> Self {
        Complex { re, im }
    }
    /// e^{iθ}.
    pub fn cis(theta: f64) -> Self {
        Complex::new(theta.cos(), theta.sin())
    }
    pub fn conj(self) -> Self {
        Complex::new(self.re, -self.im)
    }
    pub fn norm_sqr(self) -> f64 {
        self.re * self.re + self.im * self.im
    }
}

impl Add for Complex {
    type Output = Complex;
    fn add(self, o: Complex) -> Complex {
        Complex::new(self.re + o.re, self.im + o.im)
    }
}

impl Sub for Complex {
    type Output = Complex;
    fn sub(self, o: Complex) -> Complex {
        Complex::new(self.re - o.re, self.im - o.im)
    }
}

impl Mul for Complex {
    type Output = Complex;
    fn mul(self, o: Complex) -> Complex {
        Complex::new(
            self.re * o.re - self.im * o.im,
            self.re * o.im + self.im * o.re,
        )
    }
}

/// In-place radix-2 FFT, X_k = Σ x_n e^{∓2πikn/N} (− forward, + inverse, unscaled).
/// `a.len()` must be a power of two.
fn fft_pow2(a: &mut [Complex], inverse: bool) {
    let n = a.len();
    debug_assert!(n.is_power_of_two());
    if n <= 1 {
        return;
    }
    let bits = n.trailing_zeros();
    for i in 0..n {
        let j = i.reverse_bits() >> (usize::BITS - bits);
        if j > i {
            a.swap(i, j);
        }
    }
    let sign = if inverse { 1.0 } else { -1.0 };
    let mut len = 2;
    while len <= n {
        let half = len / 2;
        // Twiddles computed directly per index, not by repeated multiplication, to keep them exact
        // to rounding for long transforms.
        let twiddles: Vec<Complex> = (0..half)
            .map(|k| Complex::cis(sign * 2.0 * PI * k as f64 / len as f64))
            .collect();
        for chunk in a.chunks_exact_mut(len) {
            let (lo, hi) = chunk.split_at_mut(half);
            for ((u, v), w) in lo.iter_mut().zip(hi.iter_mut()).zip(&twiddles) {
                let t = *v * *w;
                *v = *u - t;
                *u = *u + t;
            }
        }
        len *= 2;
    }
}

/// Discrete Fourier transform of a real signal, X_k = Σ_n x_n e^{−2πikn/N}, k = 0..N, in
/// O(N log N) for any N.
pub fn dft(x: &[f64]) -> Vec<Complex> {
    let n = x.len();
    if n.is_power_of_two() || n == 0 {
        let mut a: Vec<Complex> = x.iter().map(|&v| Complex::new(v, 0.0)).collect();
        fft_pow2(&mut a, false);
        return a;
    }
    // Bluestein: kn = (k² + n² − (k − n)²)/2, so X_k = w_k Σ_n (x_n w_n) conj(w_{k−n}) with
    // w_m = e^{−iπm²/N}: a convolution, done with power-of-two FFTs of length M ≥ 2N − 1.
    let chirp: Vec<Complex> = (0..n)
        .map(|k| {
            // k² mod 2N keeps the angle small (and exact) for long signals.
            let k = k as u128;
            let m = (k * k) % (2 * n as u128);
            Complex::cis(-PI * m as f64 / n as f64)
        })
        .collect();
    let m = (2 * n - 1).next_power_of_two();
    let mut a = vec![Complex::default(); m];
    for ((slot, &v), &w) in a.iter_mut().zip(x).zip(&chirp) {
        *slot = w * Complex::new(v, 0.0);
    }
    let mut b = vec![Complex::default(); m];
    for (k, &w) in chirp.iter().enumerate() {
        b[k] = w.conj();
        if k > 0 {
            b[m - k] = w.conj();
        }
    }
    fft_pow2(&mut a, false);
    fft_pow2(&mut b, false);
    for (u, v) in a.iter_mut().zip(&b) {
        *u = *u * *v;
    }
    fft_pow2(&mut a, true);
    let scale = 1.0 / m as f64;
    chirp
        .iter()
        .zip(&a)
        .map(|(&w, &c)| w * Complex::new(c.re * scale, c.im * scale))
        .collect()
}

/// One-sided power spectrum of a signal's fluctuation about its mean: `power[k]` is the part of the
/// signal's (population) variance at `freq_hz[k] = k·fs/N`, k = 0..=N/2, so `power` sums to the
/// variance (Parseval). The mean is removed first, so `power[0]` is 0 up to rounding.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Spectrum {
    pub freq_hz: Vec<f64>,
    pub power: Vec<f64>,
    /// Length N of the transformed signal.
    pub n_samples: usize,
}

impl Spectrum {
    /// Total variance, the sum of all bins.
    pub fn variance(&self) -> f64 {
        self.power.iter().sum()
    }

    /// Fraction of the variance in bins at or below `f_hz`; 1 for a constant signal.
    pub fn fraction_below(&self, f_hz: f64) -> f64 {
        let total = self.variance();
        if total <= 0.0 {
            return 1.0;
        }
        let below: f64 = self
            .freq_hz
            .iter()
            .zip(&self.power)
            .filter(|(&f, _)| f <= f_hz)
            .map(|(_, &p)| p)
            .sum();
        below / total
    }

    /// Frequency of the strongest bin (0 for an empty or constant signal).
    pub fn peak_hz(&self) -> f64 {
        self.freq_hz
            .iter()
            .zip(&self.power)
            .skip(1)
            .fold(
                (0.0, 0.0),
                |(bf, bp), (&f, &p)| {
                    if p > bp {
                        (f, p)
                    } else {
                        (bf, bp)
                    }
                },
            )
            .0
    }

    /// Amplitude of the sinusoid each bin stands for (√(2·power), √power at DC and Nyquist).
    pub fn amplitude(&self) -> Vec<f64> {
        let nyquist = self
            .n_samples
            .is_multiple_of(2)
            .then_some(self.n_samples / 2);
        self.power
            .iter()
            .enumerate()
            .map(|(k, &p)| {
                if k == 0 || Some(k) == nyquist {
                    p.max(0.0).sqrt()
                } else {
                    (2.0 * p).max(0.0).sqrt()
                }
            })
            .collect()
    }
}

/// [`Spectrum`] of `x` sampled at `sample_rate_hz`.
pub fn power_spectrum(x: &[f64], sample_rate_hz: f64) -> Spectrum {
    let n = x.len();
    if n == 0 || !sample_rate_hz.is_finite() || sample_rate_hz <= 0.0 {
        return Spectrum::default();
    }
    let mean = x.iter().sum::<f64>() / n as f64;
    let centred: Vec<f64> = x.iter().map(|v| v - mean).collect();
    let spec = dft(&centred);
    let nf = n as f64;
    let bins = n / 2 + 1;
    let power = (0..bins)
        .map(|k| {
            let p = spec[k].norm_sqr() / (nf * nf);
            let nyquist = n.is_multiple_of(2) && k == n / 2;
            if k == 0 || nyquist {
                p
            } else {
                2.0 * p
            }
        })
        .collect();
    let freq_hz = (0..bins).map(|k| k as f64 * sample_rate_hz / nf).collect();
    Spectrum {
        freq_hz,
        power,
        n_samples: n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(x: &[f64]) -> Vec<Complex> {
        let n = x.len();
        (0..n)
            .map(|k| {
                x.iter()
                    .enumerate()
                    .fold(Complex::default(), |acc, (j, &v)| {
                        let th = -2.0 * PI * ((k * j) % n) as f64 / n as f64;
                        acc + Complex::cis(th) * Complex::new(v, 0.0)
                    })
            })
            .collect()
    }

    #[test]
    fn dft_matches_the_definition_for_any_length() {
        for n in [1usize, 2, 3, 5, 8, 37, 64, 100, 243] {
            let x: Vec<f64> = (0..n)
                .map(|i| ((i * 7919) % 101) as f64 / 10.0 - 5.0 + (i as f64 * 0.3).sin())
                .collect();
            let fast = dft(&x);
            let slow = naive(&x);
            assert_eq!(fast.len(), n);
            for (a, b) in fast.iter().zip(&slow) {
                assert!(
                    (*a - *b).norm_sqr().sqrt() <= 1e-9 * (1.0 + b.norm_sqr().sqrt()),
                    "n {n}: {a:?} vs {b:?}"
                );
            }
        }
    }

    #[test]
    fn power_sums_to_the_variance_and_amplitude_recovers_a_sinusoid() {
        for n in [1000usize, 1001, 1024] {
            let fs = 100.0;
            let x: Vec<f64> = (0..n)
                .map(|i| {
                    let t = i as f64 / fs;
                    3.0 + 2.0 * (2.0 * PI * 5.0 * t).sin() + 0.1 * ((i * 31) % 17) as f64
                })
                .collect();
            let mean = x.iter().sum::<f64>() / n as f64;
            let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64;
            let s = power_spectrum(&x, fs);
            assert_eq!(s.power.len(), n / 2 + 1);
            assert!((s.variance() - var).abs() < 1e-9 * var, "n {n}");
            assert!(s.power[0].abs() < 1e-12);
            assert!((s.peak_hz() - 5.0).abs() < fs / n as f64);
        }
        // 5 Hz falls on a bin for N = 1000 at 100 Hz: the amplitude there is the sinusoid's.
        let x: Vec<f64> = (0..1000)
            .map(|i| 2.0 * (2.0 * PI * 5.0 * i as f64 / 100.0).sin())
            .collect();
        let s = power_spectrum(&x, 100.0);
        let amp = s.amplitude();
        assert!((amp[50] - 2.0).abs() < 1e-9, "{}", amp[50]);
        assert!(power_spectrum(&[], 100.0).power.is_empty());
        assert_eq!(power_spectrum(&[1.0; 10], 100.0).fraction_below(0.9), 1.0);
    }
}
