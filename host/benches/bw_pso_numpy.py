#!/usr/bin/env python3
"""Peer of `plantlab bench`'s Bouc-Wen PSO figure: the same search written with numpy.

The same PSO (linearly decreasing inertia 0.9 -> 0.4, c1 = c2 = 2, velocity clamp 20 % of the
range, absorbing walls), the same random stream (SplitMix64, drawn in the same order), the same
cost (free-run MSE of the benchmark's Bouc-Wen model, trapezoidal rule with a Newton iteration on
z, input upsampled x20 by FFT zero-padding, 4096-sample periodic warm-up), vectorised over the
particles: one time loop advances the whole swarm. Prints one JSON line:
{"seconds": ..., "cost": ..., "evaluations": ..., "x": [...]}.
"""
import argparse
import json
import time

import numpy as np

MASK = (1 << 64) - 1
FS, SUB, WARMUP = 750.0, 20, 4096
BETA = 1e3
LO = np.array([0.5, 0.0, 1e4, 1e4, 0.0, -3.0])
HI = np.array([5.0, 50.0, 1e5, 1e5, 3.0, 1.0])


class SplitMix64:
    def __init__(self, seed):
        self.state = seed & MASK

    def uniform(self):
        self.state = (self.state + 0x9E3779B97F4A7C15) & MASK
        z = self.state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
        z ^= z >> 31
        return (z >> 11) * (1.0 / (1 << 53))


def upsample(u, factor):
    n = len(u)
    spec = np.fft.fft(u)
    wide = np.zeros(n * factor, dtype=complex)
    half = n // 2
    wide[: half + 1] = spec[: half + 1]
    wide[n * factor - (n - half) + 1 :] = spec[half + 1 :]
    if n % 2 == 0:
        wide[half] = spec[half] * 0.5
        wide[n * factor - half] = spec[half] * 0.5
    return np.fft.ifft(wide).real * factor


def mse(xs, fine, measured):
    """Free-run MSE of every particle in `xs` (rows: mL, cL, kL, alpha, gamma, delta)."""
    m, c, k, alpha = xs[:, 0], xs[:, 1], xs[:, 2], xs[:, 3]
    bg, bd = BETA * xs[:, 4], BETA * xs[:, 5]
    h2 = 0.5 / (FS * SUB)
    inv_m = 1.0 / m
    h2_m = h2 * inv_m
    inv_d = 1.0 / (1.0 + h2 * c * inv_m + h2 * h2 * k * inv_m)
    dv_dz = -h2_m * inv_d
    n = len(fine)
    warm = min(n, WARMUP * SUB)
    j = (n - warm) % n
    p_count = len(xs)
    y = np.zeros(p_count)
    v = np.zeros(p_count)
    z = np.zeros(p_count)
    dz = np.zeros(p_count)
    a = fine[j] * inv_m
    sse = np.zeros(p_count)
    bad = np.zeros(p_count, dtype=bool)
    samples = len(measured)
    for step in range(warm + samples * SUB):
        if step >= warm and j % SUB == 0:
            bad |= ~np.isfinite(y) | (np.abs(y) > 1.0)
            e = y - measured[j // SUB]
            sse += e * e
        u1 = fine[j + 1] if j + 1 < n else fine[0]
        p = v + h2 * a + h2_m * (u1 - k * y - k * h2 * v)
        zn = z + 2.0 * h2 * dz
        vn = (p - h2_m * zn) * inv_d
        for _ in range(8):
            r = zn - z - h2 * (dz + alpha * vn - bg * np.abs(vn) * zn - bd * vn * np.abs(zn))
            g_v = alpha - bg * np.sign(vn) * zn - bd * np.abs(zn)
            g_z = -bg * np.abs(vn) - bd * vn * np.sign(zn)
            delta = r / (1.0 - h2 * (g_v * dv_dz + g_z))
            zn = zn - delta
            vn = (p - h2_m * zn) * inv_d
            if not np.any(np.abs(delta) > 1e-9):
                break
        y = y + h2 * (v + vn)
        v, z = vn, zn
        a = (u1 - c * v - k * y - z) * inv_m
        dz = alpha * v - bg * np.abs(v) * z - bd * v * np.abs(z)
        j = j + 1 if j + 1 < n else 0
    cost = sse / samples
    cost[bad | ~np.isfinite(cost)] = np.inf
    return cost


def pso(cost, particles, iterations, seed):
    rng = SplitMix64(seed)
    dim = len(LO)
    vmax = 0.2 * (HI - LO)
    x = np.array([[LO[d] + rng.uniform() * (HI[d] - LO[d]) for d in range(dim)] for _ in range(particles)])
    v = np.array([[(2.0 * rng.uniform() - 1.0) * vmax[d] for d in range(dim)] for _ in range(particles)])
    costs = cost(x)
    evaluations = particles
    pbest, pbest_cost = x.copy(), costs.copy()
    i = int(np.argmin(pbest_cost))
    gbest, gbest_cost = x[i].copy(), pbest_cost[i]
    for it in range(iterations):
        w = 0.9 + (0.4 - 0.9) * min(it / (max(iterations, 2) - 1), 1.0)
        r = np.array([[rng.uniform() for _ in range(2 * dim)] for _ in range(particles)])
        r1, r2 = r[:, 0::2], r[:, 1::2]
        vel = w * v + 2.0 * r1 * (pbest - x) + 2.0 * r2 * (gbest - x)
        v = np.clip(vel, -vmax, vmax)
        moved = x + v
        x = np.clip(moved, LO, HI)
        v[x != moved] = 0.0
        costs = cost(x)
        evaluations += particles
        better = costs < pbest_cost
        pbest[better], pbest_cost[better] = x[better], costs[better]
        i = int(np.argmin(pbest_cost))
        if pbest_cost[i] < gbest_cost:
            gbest, gbest_cost = pbest[i].copy(), pbest_cost[i]
    return gbest, gbest_cost, evaluations


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--train", required=True)
    ap.add_argument("--samples", type=int, default=8192)
    ap.add_argument("--particles", type=int, default=40)
    ap.add_argument("--iterations", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    data = np.loadtxt(args.train, delimiter=",", skiprows=1)
    u, y = data[:, 0], data[:, 1]
    fine = upsample(u, SUB)
    measured = y[: args.samples]
    start = time.perf_counter()
    with np.errstate(all="ignore"):
        x, c, evals = pso(lambda xs: mse(xs, fine, measured), args.particles, args.iterations, args.seed)
    seconds = time.perf_counter() - start
    print(json.dumps({"seconds": seconds, "cost": float(c), "evaluations": evals, "x": x.tolist()}))


if __name__ == "__main__":
    main()
