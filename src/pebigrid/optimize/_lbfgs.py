"""The L-BFGS search direction shared by the 2D and 3D centroidal optimisers."""

from __future__ import annotations

import numpy as np

#: Relative energy changes below this are rounding, not progress (the energy of the same
#: sites in local and in map coordinates agrees to ~1e-13): the line search does not try
#: steps that could only find such a change, so the frame does not decide the grid.
_NOISE = 1e-11
#: A direction that lowers the energy only for steps below this fraction of itself is no
#: descent worth taking: such a step and its curvature pair are round-off (in map
#: coordinates they differ from those in local ones and steer the iteration apart).
_MIN_STEP = 1e-6


def lbfgs_direction(g, dinv, mem):
    """``-H g`` by the two-loop recursion over the pairs ``mem = [(s, y, 1 / s.y), ...]``
    (oldest first), with the initial inverse Hessian ``gamma · diag(dinv)``, ``gamma =
    s.y / (y . dinv y)`` of the newest pair (1 without pairs)."""
    q = g.copy()
    alphas = []
    for s, y, rho in reversed(mem):
        a = rho * float(np.sum(s * q))
        q -= a * y
        alphas.append(a)
    if mem:
        s, y, _ = mem[-1]
        gamma = float(np.sum(s * y)) / float(np.sum(y * y * dinv))
    else:
        gamma = 1.0
    r = gamma * dinv * q
    for (s, y, rho), a in zip(mem, reversed(alphas)):
        b = rho * float(np.sum(y * r))
        r += (a - b) * s
    return -r


def lbfgs_step(x, E, g, dinv, mem, *, project, evaluate, gradient, memory, max_backtrack,
               armijo=1e-4, blocked=None, blocked_step=None):
    """One projected L-BFGS iteration of the 2D and 3D centroidal optimisers.

    The direction is :func:`lbfgs_direction` (the preconditioned gradient ``-dinv g``,
    a Lloyd step, without memory or when the model points uphill); rows ``blocked`` (an
    active set: sites whose Lloyd target is infeasible) take ``blocked_step`` instead and
    are left out of the model.  A backtracking line search (safeguarded quadratic
    interpolation, at most ``max_backtrack`` trials) of the projected points
    ``project(x + alpha d, x)`` accepts the first with sufficient decrease (Armijo),
    trying no step whose first-order decrease is below ``_NOISE`` times the energy; if
    none does, the memory is dropped and the Lloyd direction tried once more.

    ``evaluate(x)`` returns the integrals (with ``.energy``) or None where the energy is
    undefined (taken as infinite); ``gradient(r)`` the energy gradient of the free rows.
    Returns ``(x_new, r_new)``, or None when no step lowers the energy; the pair
    ``(s, y)`` of an accepted step joins ``mem`` (at most ``memory`` pairs).
    """
    ga = g
    if blocked is not None and blocked.size:
        ga = g.copy()
        ga[blocked] = 0.0
    for _attempt in range(2):
        d = lbfgs_direction(ga, dinv, mem) if mem else -dinv * ga
        if blocked is not None and blocked.size:
            d[blocked] = blocked_step
        gd = float(np.sum(g * d))
        if not gd < 0 and mem:
            mem.clear()
            continue
        alpha = 1.0
        for _ in range(max_backtrack):
            if alpha < _MIN_STEP or -alpha * gd <= _NOISE * abs(E):
                # a decrease this small is below the energy's rounding in map
                # coordinates: whether it is "found" would depend on the frame
                break
            xt = project(x + alpha * d, x)
            step = xt - x
            if not np.any(step):
                break
            rt = evaluate(xt)
            Et = rt.energy if rt is not None else np.inf
            if Et <= E + armijo * min(float(np.sum(g * step)), 0.0):
                s = step.copy()
                y = gradient(rt) - g
                if blocked is not None and blocked.size:
                    s[blocked] = 0.0
                    y[blocked] = 0.0
                sy = float(np.sum(s * y))
                if sy > 1e-12 * float(np.linalg.norm(s)) * float(np.linalg.norm(y)):
                    mem.append((s, y, 1.0 / sy))
                    if len(mem) > memory:
                        mem.pop(0)
                return xt, rt
            den = 2.0 * (Et - E - gd * alpha)
            a_new = -gd * alpha * alpha / den if np.isfinite(den) and den > 0 and gd < 0 \
                else 0.5 * alpha
            alpha = min(max(a_new, 0.1 * alpha), 0.5 * alpha)
        if not mem:
            return None
        mem.clear()  # retry from the preconditioned gradient (a Lloyd step)
    return None


def iterate(x, r, *, step, measure, gradient, max_iter, tol, callback, evaluations):
    """The centroidal iteration of :func:`~pebigrid.cpg_2d` and :func:`~pebigrid.cpg_3d`.

    ``step(x, r, E, g, mem)`` makes one move (a Lloyd step or :func:`lbfgs_step`) and
    returns ``(x_new, r_new)``, or the reason to stop (a string: ``"line search
    failed"``, ``"energy rose"``); ``measure(x, r)`` the stationarity that ``tol``
    bounds; ``gradient(r)`` the energy gradient of the free sites; ``callback(it, E,
    |g|)`` returning true stops; ``evaluations()`` the energy evaluations so far.

    Returns ``(x, r, stop, iterations, energies, gradient_norms, evaluation_counts)``.
    """
    E = r.energy
    g = gradient(r)
    energies, gnorms, counts = [E], [float(np.linalg.norm(g))], [evaluations()]
    stop = "converged" if measure(x, r) <= tol else "max_iter"
    it = 0
    mem: list = []
    while stop == "max_iter" and it < max_iter:
        moved = step(x, r, E, g, mem)
        if isinstance(moved, str):
            stop = moved
            break
        it += 1
        x, r = moved
        E = r.energy
        g = gradient(r)
        energies.append(E)
        gnorms.append(float(np.linalg.norm(g)))
        counts.append(evaluations())
        off = measure(x, r)
        halt = callback is not None and bool(callback(it, E, gnorms[-1]))
        if off <= tol:
            stop = "converged"
        elif halt:
            stop = "callback"
    return x, r, stop, it, energies, gnorms, counts
