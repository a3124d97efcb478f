"""Writes kernels_reference.csv: the PCC kernels and their first two derivatives to 40 digits
(mpmath), the independent reference `tests/kernels.rs` checks the Rust kernels against.

Run: `python3 tests/data/make_kernels_reference.py` (needs `mpmath`); it writes next to itself,
atomically. The points cover both branches of the kernels (Taylor below 2 rad, closed forms
above), the switch, and t → 0.
"""

import csv
import os
import random
from pathlib import Path

import mpmath as mp

mp.mp.dps = 40

KERNELS = {
    "sin_over_t": lambda x: mp.sin(x) / x,
    "one_minus_cos_over_t": lambda x: (1 - mp.cos(x)) / x,
    "one_minus_cos_over_t2": lambda x: (1 - mp.cos(x)) / x**2,
    "t_minus_sin_over_t2": lambda x: (x - mp.sin(x)) / x**2,
}

# Limits at t = 0 (value, d1, d2), from the series.
AT_ZERO = {
    "sin_over_t": (1, 0, mp.mpf(-1) / 3),
    "one_minus_cos_over_t": (0, mp.mpf(1) / 2, 0),
    "one_minus_cos_over_t2": (mp.mpf(1) / 2, 0, mp.mpf(-1) / 12),
    "t_minus_sin_over_t2": (0, mp.mpf(1) / 6, 0),
}


def points():
    rng = random.Random(20261218)
    fixed = [0.0, 1e-300, 1e-12, -1e-8, 1e-4, 0.5, -0.999, 1.0, 1.5, -1.9, 1.999999, 2.0]
    fixed += [2.000001, -2.5, 3.0, 4.0, -6.0, 10.0]
    return (
        fixed
        + [rng.uniform(-2.0, 2.0) for _ in range(60)]
        + [rng.uniform(2.0, 8.0) * rng.choice([-1, 1]) for _ in range(20)]
    )


def main():
    target = Path(__file__).with_name("kernels_reference.csv")
    partial = target.with_suffix(".csv.partial")
    with open(partial, "w", newline="") as out:
        w = csv.writer(out)
        w.writerow(["t", "kernel", "value", "d1", "d2"])
        for t in points():
            x = mp.mpf(t)  # the double exactly
            for name, f in KERNELS.items():
                if t == 0.0:
                    jet = AT_ZERO[name]
                else:
                    # Enough digits for the cancellation in 1 − cos t and t − sin t at small t.
                    digits = 40 + 3 * max(0, int(-mp.log10(abs(x))))
                    with mp.workdps(digits):
                        jet = tuple(mp.diff(f, x, k) for k in range(3))
                w.writerow(
                    [repr(t), name] + [mp.nstr(v, 25, min_fixed=-1, max_fixed=1) for v in jet]
                )
            w.writerow([repr(t), "sin", mp.nstr(mp.sin(x), 25), "0", "0"])
            w.writerow([repr(t), "cos", mp.nstr(mp.cos(x), 25), "0", "0"])
    os.replace(partial, target)


if __name__ == "__main__":
    main()
