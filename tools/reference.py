#!/usr/bin/env python3
"""Reference numbers from independent formulations, for tests/tests/cross_check.rs.

Run: python3 tools/reference.py > tests/data/reference.json
Needs numpy, scipy and sympy (pip install numpy scipy sympy). Nothing in the
Rust code is reused: the model, the gains and the observer are rebuilt here
from docs/design/control.md section 1.

1. State-feedback gains by exact rational coefficient matching (sympy):
   det(sI - A + B K) is affine in K for one input, so the four coefficients
   give a linear system for K. Independent of Ackermann's formula.
2. The disturbance observer in its unscaled 12-state z-form exactly as
   docs/design/control.md section 1 writes it, discretised with scipy.linalg.expm of the Van Loan
   matrix [[F T, G T, 0], [0, 0, I], [0, 0, 0]] (state linear between samples,
   torque held), driven by a fixed input sequence.
"""
import json
import math

import numpy as np
import scipy.linalg
import sympy as sp

M1, M2, K, B1, B2 = "2.2e-6", "4.0e-6", "0.14", "1.18e-4", "9.85e-5"
T = 0.0005


def model(rational):
    conv = sp.Rational if rational else float
    m1, m2, k, b1, b2 = (conv(v) for v in (M1, M2, K, B1, B2))
    a = [[0, 1, 0, 0], [-k / m1, -b1 / m1, k / m1, 0], [0, 0, 0, 1], [k / m2, 0, -k / m2, -b2 / m2]]
    b = [0, 1 / m1, 0, 0]
    return a, b


def gains(poles):
    a, b = model(True)
    A = sp.Matrix(a)
    B = sp.Matrix(b)
    ks = sp.symbols("k1:5")
    Kr = sp.Matrix([ks])
    s = sp.symbols("s")
    char = sp.Poly((s * sp.eye(4) - A + B * Kr).det(), s)
    want = sp.Poly(sp.prod([s - sp.Rational(str(p)) for p in poles]), s)
    eqs = [sp.Eq(c1, c2) for c1, c2 in zip(char.all_coeffs()[1:], want.all_coeffs()[1:])]
    sol = sp.solve(eqs, ks, dict=True)[0]
    return [float(sol[k]) for k in ks]


def observer_trace(g, steps):
    a, b = model(False)
    A = np.array(a)
    B = np.array(b).reshape(4, 1)
    I4 = np.eye(4)
    L1, L2, L3 = 3 * g, 3 * g * g, g ** 3
    F = np.block([[-L1 * I4, I4, 0 * I4], [-L2 * I4, 0 * I4, I4], [-L3 * I4, 0 * I4, 0 * I4]])
    AL = A + L1 * I4
    G = np.block([[L1 * AL - L2 * I4, L1 * B], [L2 * AL - L3 * I4, L2 * B], [L3 * AL, L3 * B]])
    n, m = 12, 5
    M = np.zeros((n + 2 * m, n + 2 * m))
    M[:n, :n] = F * T
    M[:n, n:n + m] = G * T
    M[n:n + m, n + m:] = np.eye(m)
    E = scipy.linalg.expm(M)
    phi, g0, g1 = E[:n, :n], E[:n, n:n + m], E[:n, n + m:]

    def x_at(k):
        t = k * T
        return np.array([0.01 * math.sin(7 * t) + 0.003 * t, 0.07 * math.cos(7 * t) + 0.003,
                         0.004 * math.sin(5 * t + 0.3), 0.02 * math.cos(5 * t + 0.3)])

    def u_at(k):
        return 2e-3 * math.sin(40 * k * T) + 1e-3

    x0 = x_at(0)
    z = np.concatenate([L1 * x0, L2 * x0, L3 * x0])
    out = []
    for k in range(1, steps + 1):
        xp, xk = x_at(k - 1), x_at(k)
        w0 = np.concatenate([xp, [u_at(k - 1)]])
        dw = np.concatenate([xk - xp, [0.0]])
        z = phi @ z + g0 @ w0 + g1 @ dw
        est = [z[:4] - L1 * xk, z[4:8] - L2 * xk, z[8:] - L3 * xk]
        out.append({"k": k, "dis": est[0].tolist(), "dis_dot": est[1].tolist(), "dis_ddot": est[2].tolist()})
    return out


def main():
    result = {
        "model": {"m1_kgm2": float(M1), "m2_kgm2": float(M2), "k_nm_per_rad": float(K), "b1_nms_per_rad": float(B1), "b2_nms_per_rad": float(B2)},
        "sample_period_s": T,
        "gains": [{"poles": p, "k": gains(p)} for p in ([-75, -75, -100, -100], [-120, -120, -125, -125], [-50, -80, -300, -900])],
        "observer": [{"g": g, "trace": observer_trace(g, 400)[::20]} for g in (100.0, 1000.0)],
        "observer_inputs": "x(k) = [0.01 sin(7t) + 0.003 t, 0.07 cos(7t) + 0.003, 0.004 sin(5t + 0.3), 0.02 cos(5t + 0.3)], "
                           "u(k) = 2e-3 sin(40 t) + 1e-3, t = k T; seeded at x(0) with zero estimates",
    }
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
