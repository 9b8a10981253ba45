"""Pure-numpy twin of fortran/viscoplastic.f90 (the 304L return mapping), vectorised over points.

Same formulation and the same scalar Newton iteration, with LAPACK's ``eigh`` in place of the
kernel's Jacobi rotations; the two must agree to round-off (tests/test_steel304l.py).
"""

import numpy as np

(RHO0, MU0, BULK, S, GAMMA0, CV, SIGMA_Y, SIGMA_0, N, M1, M2, EPS0, EPSDOT0, EPSDOT_T, T0, TM, L,
 BETA, W_COMPRESSION, W_PLASTIC, ETA_LIM, W_DISSIPATION, LEGACY) = range(23)


def det3(a):
    return (a[:, 0, 0] * (a[:, 1, 1] * a[:, 2, 2] - a[:, 1, 2] * a[:, 2, 1])
            - a[:, 0, 1] * (a[:, 1, 0] * a[:, 2, 2] - a[:, 1, 2] * a[:, 2, 0])
            + a[:, 0, 2] * (a[:, 1, 0] * a[:, 2, 1] - a[:, 1, 1] * a[:, 2, 0]))


def cold_pressure(eta, par):
    """p_c(eta), dp_c/deta and u = int_0^eta p_c of the Mie-Gruneisen cold curve."""
    k, s, g, lim = par[BULK], par[S], par[GAMMA0], par[ETA_LIM]
    x = np.clip(eta, 0.0, lim)
    pc = k * x * (1 - 0.5 * g * x) / (1 - s * x) ** 2
    dpc = k * (1 + (s - g) * x) / (1 - s * x) ** 3
    xs = s * x
    small = xs < 0.1
    i1 = np.where(small, 0.0, (xs / (1 - xs) + np.log1p(-xs)) / max(s, 1e-300) ** 2)
    i2 = np.where(small, 0.0, (xs * (2 - xs) / (1 - xs) + 2 * np.log1p(-xs)) / max(s, 1e-300) ** 3)
    ks = np.arange(2, 21)
    series1 = np.sum((ks - 1) / ks * xs[:, None] ** (ks - 2), axis=1) * x**2
    series2 = np.sum((1 - 2 / ks[1:]) * xs[:, None] ** (ks[1:] - 3), axis=1) * x**3
    u = k * np.where(small, series1 - 0.5 * g * series2, i1 - 0.5 * g * i2)
    beyond = np.maximum(eta - lim, 0.0)
    u = u + (pc + 0.5 * dpc * beyond) * beyond
    pc = pc + dpc * beyond
    tension = eta < 0
    pc = np.where(tension, k * eta, pc)
    dpc = np.where(tension, k, dpc)
    u = np.where(tension, 0.5 * k * eta**2, u)
    return pc, dpc, u


def overstress(y, kin, par):
    """sigma_0 phi / sigma_0 and its y-derivative: inverse of eq. (10a) / continuous (10b)."""
    m1, m2 = par[M1], par[M2]
    low = y <= kin[1]
    phi = np.where(low, np.exp((y - kin[0]) / m1),
                   np.exp((kin[1] - kin[0]) / m1 + (y - kin[1]) / m2))
    return phi, phi / np.where(low, m1, m2)


def plastic_increment(s_exc, mu, yld, eps_n, h_n, kin, guess, par, tol=1e-9, max_iter=100):
    """Safeguarded Newton in y = ln(delta) for the plastic-strain increment, all points at once;
    warm start from ``guess`` (the previous increment) where it is > 0."""
    sig0, n, eps0, m1, m2 = par[SIGMA_0], par[N], par[EPS0], par[M1], par[M2]
    bound = s_exc / (3 * mu)
    y_elastic = np.log(bound)
    lz = np.log(s_exc / sig0)
    lzt = (kin[1] - kin[0]) / m1
    bound = np.minimum(bound, np.where(lz <= lzt, np.exp(kin[0] + m1 * lz),
                                       np.exp(kin[1] + m2 * (lz - lzt))))
    with np.errstate(divide="ignore", over="ignore"):
        ep = np.where(yld > 0, n * np.log(h_n + s_exc / np.where(yld > 0, yld, 1.0)) + np.log(eps0),
                      np.inf)
        hard = np.where(ep < 700, np.maximum(np.exp(np.minimum(ep, 700)) - eps_n, 1e-308), np.inf)
        warm = guess > 0
        y = np.where(warm, np.minimum(np.log(np.where(warm, guess, 1.0)), y_elastic),
                     np.log(np.minimum(bound, hard)))
    yhi = np.where(warm, y_elastic, y)
    ylo = y - 80
    iters = np.zeros(len(y), dtype=int)
    active = np.ones(len(y), dtype=bool)
    for it in range(1, max_iter + 1):
        idx = np.flatnonzero(active)
        if len(idx) == 0:
            break
        iters[idx] = it
        yi = y[idx]
        delta = np.exp(yi)
        phi, dphi = overstress(yi, kin, par)
        e = eps_n[idx] + delta
        h = np.exp(np.log(e / eps0) / n)
        r = s_exc[idx] - 3 * mu[idx] * delta - yld[idx] * (h - h_n[idx]) - sig0 * phi
        dr = -3 * mu[idx] * delta - yld[idx] * h * delta / (n * e) - sig0 * dphi
        yhi[idx] = np.where(r < 0, yi, yhi[idx])
        ylo[idx] = np.where(r > 0, yi, ylo[idx])
        with np.errstate(invalid="ignore", divide="ignore"):
            step = np.where(r == 0, 0.0, r / dr)
        done = (r == 0) | (np.abs(step) < tol)
        ynew = yi - step
        outside = ~((ynew > ylo[idx]) & (ynew < yhi[idx]))
        ynew = np.where(done | ~outside, ynew, 0.5 * (ylo[idx] + yhi[idx]))
        y[idx] = ynew
        active[idx[done]] = False
    return np.exp(y), iters


def step_dissipation(delta, dt, par):
    """int_0^delta sigma_0 phi(d / dt) dd by adaptive quadrature of the overstress, split at the
    transition increment epsdot_t dt (0 where delta = 0)."""
    from scipy.integrate import quad
    kin = np.log(np.array([par[EPSDOT0], par[EPSDOT_T]]) * dt)

    def phi(d):
        return overstress(np.log(np.array([d])), kin, par)[0][0]

    d = np.zeros(len(delta))
    d_t = par[EPSDOT_T] * dt
    for i in np.flatnonzero(delta > 0):
        pieces = [(0.0, min(delta[i], d_t))] + ([(d_t, delta[i])] if delta[i] > d_t else [])
        d[i] = par[SIGMA_0] * sum(quad(phi, a, b, epsabs=0, epsrel=1e-13, limit=200)[0]
                                  for a, b in pieces)
    return d


def update(par, dt, F, state):
    """One step of all points from ``state`` (the dict of Steel304L.initial_state) to ``F``:
    returns (new state dict, Cauchy stress (M,3,3), W (M,))."""
    F = np.asarray(F, dtype=float)
    Fp, eps_p = state["Fp"], state["plastic_strain"]
    temp, wp = state["temperature"], state["plastic_work"]
    m = len(F)
    jac = det3(F)
    ok = jac > 0
    cof = np.empty_like(Fp)
    a = Fp
    cof[:, 0, 0] = a[:, 1, 1] * a[:, 2, 2] - a[:, 1, 2] * a[:, 2, 1]
    cof[:, 0, 1] = a[:, 0, 2] * a[:, 2, 1] - a[:, 0, 1] * a[:, 2, 2]
    cof[:, 0, 2] = a[:, 0, 1] * a[:, 1, 2] - a[:, 0, 2] * a[:, 1, 1]
    cof[:, 1, 0] = a[:, 1, 2] * a[:, 2, 0] - a[:, 1, 0] * a[:, 2, 2]
    cof[:, 1, 1] = a[:, 0, 0] * a[:, 2, 2] - a[:, 0, 2] * a[:, 2, 0]
    cof[:, 1, 2] = a[:, 0, 2] * a[:, 1, 0] - a[:, 0, 0] * a[:, 1, 2]
    cof[:, 2, 0] = a[:, 1, 0] * a[:, 2, 1] - a[:, 1, 1] * a[:, 2, 0]
    cof[:, 2, 1] = a[:, 0, 1] * a[:, 2, 0] - a[:, 0, 0] * a[:, 2, 1]
    cof[:, 2, 2] = a[:, 0, 0] * a[:, 1, 1] - a[:, 0, 1] * a[:, 1, 0]
    d = a[:, 0, 0] * cof[:, 0, 0] + a[:, 0, 1] * cof[:, 1, 0] + a[:, 0, 2] * cof[:, 2, 0]
    fp_adj = cof / d[:, None, None]
    fe = F @ fp_adj
    ce = np.swapaxes(fe, 1, 2) @ fe
    c, v = np.linalg.eigh(ce)
    c = np.maximum(c, np.finfo(float).tiny)
    e = 0.5 * np.log(c)
    edev = e - e.sum(axis=1, keepdims=True) / 3
    soft = np.maximum(0.0, 1 - (temp - par[T0]) / (par[TM] - par[T0]))
    mu = par[MU0] * soft
    yld = np.where(soft > 0, par[SIGMA_Y] * soft ** par[L], 0.0)
    eta = 1 - jac
    pc, dpc, u = cold_pressure(eta, par)
    a_th = par[GAMMA0] * par[RHO0] * par[CV] * (temp - par[T0])
    p = pc + a_th
    sig_tr = mu * np.sqrt(6 * np.sum(edev**2, axis=1))
    h_n = np.where(eps_p > 0, (np.maximum(eps_p, 1e-300) / par[EPS0]) ** (1 / par[N]), 0.0)
    s_exc = sig_tr - yld * (1 + h_n)
    delta = np.zeros(m)
    iters = np.zeros(m)
    plastic = ok & (dt > 0) & (mu > 0) & (s_exc > 0)
    Fp_new = Fp.copy()
    if dt > 0 and np.any(plastic):
        kin = np.log(np.array([par[EPSDOT0], par[EPSDOT_T]]) * dt)
        i = np.flatnonzero(plastic)
        delta[i], iters[i] = plastic_increment(s_exc[i], mu[i], yld[i], eps_p[i], h_n[i], kin,
                                               state["plastic_rate"][i] * dt, par)
        k = 3 * mu[i] * delta[i] / sig_tr[i]
        a = v[i] * np.exp(k[:, None] * edev[i])[:, None, :]
        Fp_new[i] = a @ np.swapaxes(v[i], 1, 2) @ Fp[i]
        edev[i] = (1 - k)[:, None] * edev[i]
    tau = 2 * mu[:, None] * edev - (jac * p)[:, None]
    a = fe @ v
    sigma = np.einsum("mik,mjk,mk->mij", a, a, tau / c) / jac[:, None, None]
    dwp = (sig_tr - 3 * mu * delta) * delta
    wp_new = wp + dwp
    w = mu * np.sum(edev**2, axis=1) + par[W_PLASTIC] * wp_new
    if par[LEGACY]:
        w += np.where(eta < 0, u, par[W_COMPRESSION] * u)
    elif par[W_COMPRESSION]:   # the free energy relative to the stress-free state at T
        w += np.where(eta < 0, 0.5 * p**2 / par[BULK], u + a_th * eta + 0.5 * a_th**2 / par[BULK])
    else:                      # tensile mean stress only
        w += np.where(p < 0, 0.5 * p**2 / par[BULK], 0.0)
    if par[W_DISSIPATION] and dt > 0:
        w += step_dissipation(delta, dt, par)
    new = {
        "Fp": Fp_new,
        "plastic_strain": eps_p + delta,
        "temperature": temp + par[BETA] * dwp / (par[RHO0] * par[CV]),
        "plastic_work": wp_new,
        "plastic_rate": delta / dt if dt > 0 else np.zeros(m),
        "wave_speed": np.sqrt(np.maximum(jac**2 * dpc + 4 * mu / 3, 0) / par[RHO0]),
        "newton_iterations": iters,
    }
    # inverted points (det F <= 0): NaN stress and W, state kept, no flow reported
    new["plastic_rate"][~ok] = 0.0
    new["newton_iterations"][~ok] = 0.0
    for name in ("Fp", "plastic_strain", "temperature", "plastic_work", "wave_speed"):
        new[name][~ok] = state[name][~ok]
    sigma[~ok] = np.nan
    w[~ok] = np.nan
    return new, sigma, w
