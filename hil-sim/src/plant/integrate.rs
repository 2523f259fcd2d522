//! Fixed-step integration shared by the plants.

/// One classical Runge–Kutta step of `h` seconds of `x' = f(x)`.
#[inline]
pub fn rk4_step<const N: usize>(x: &mut [f64; N], h: f64, f: impl Fn(&[f64; N]) -> [f64; N]) {
    let add = |k: &[f64; N], s: f64| -> [f64; N] { core::array::from_fn(|i| x[i] + s * k[i]) };
    let k1 = f(x);
    let k2 = f(&add(&k1, 0.5 * h));
    let k3 = f(&add(&k2, 0.5 * h));
    let k4 = f(&add(&k3, h));
    for i in 0..N {
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rk4_integrates_the_exponential_to_fourth_order() {
        let mut x = [1.0];
        for _ in 0..100 {
            rk4_step(&mut x, 0.01, |x| [-x[0]]);
        }
        assert!((x[0] - (-1.0f64).exp()).abs() < 1e-10);
    }
}
