"""Minimum time: the maneuver in the fewest whole wingbeats inside every limit.

The horizon T (wingbeats) is a decision variable over N equal control intervals and minimised
(the free-horizon NLP of ManeuverProblem); T* is the minimum time of the averaged model. The
kinematics can change only at wingbeat boundaries, so the maneuver is then flown in
n = ceil(T*) whole wingbeats at minimum effort, with the quadrature and torque corrections; if
that has no solution, n + 1, n + 3, n + 7, n + 15, and the gap between the last without and
the first with a solution bisected (at a fast turn the corrected model needs several more
wingbeats than the NLP's own quadrature says). Where the free-horizon problem does not
converge (the time-optimal maneuver rides the torque, rate and tilt bounds at once), a
shortening search in whole wingbeats with the NLP's own quadrature stands in for it. T* is a
local optimum of a nonconvex problem: n is minimal for the solutions IPOPT finds, not a global
certificate.
"""

from __future__ import annotations

import math

import numpy as np

from vifs_sym.body import BODY
from vifs_sym.controls import CONTROLS

from .collocation import OCPError
from .maneuver import MOTION, Maneuver, ManeuverError, ManeuverProblem, ManeuverResult, nlp_stats
from .maneuver_verify import verify as verify_result


def resample(x_old: np.ndarray, z_old: np.ndarray, T_old: float, n: int):
    """States (N+1, 12) and controls (N, 8) over a horizon of T_old wingbeats, stretched to
    n wingbeats (velocities and rates scaled to match)."""
    N = z_old.shape[0]
    s_old, s_new = np.linspace(0, 1, N + 1), np.linspace(0, 1, n + 1)
    x = np.array([np.interp(s_new, s_old, x_old[:, i]) for i in range(BODY.size)]).T
    BODY.set(x, MOTION, BODY.get(x, MOTION) * (T_old / n))
    mid_old, mid_new = (np.arange(N) + 0.5) / N, (np.arange(n) + 0.5) / n
    z = np.array([np.interp(mid_new, mid_old, z_old[:, i]) for i in range(len(CONTROLS))]).T
    return x, z


def minimum_time(problem: ManeuverProblem, man: Maneuver, n_guess: int = 20, n_max: int = 400,
                 time_iter: int = 800, verify: bool = True) -> ManeuverResult:
    """The maneuver in the fewest whole wingbeats inside every limit, flown with minimum
    effort.

    1. The minimum-effort maneuver in n_guess wingbeats (a feasible start; quick where it
       exists), or in 1.5 times as many while it has no solution.
    2. The free-time problem from it: the horizon T (wingbeats) over N = n_guess equal
       control intervals, minimised, within time_iter IPOPT iterations. Converged, T* is
       the minimum time of the averaged model and n = ceil(T*); the time-optimal controls
       of a turn ride the torque, rate and tilt bounds at once, and IPOPT needs hundreds
       of iterations (the 33 mm hop 371, the 90 deg turn 487: hence the budget of 800,
       affordable with the compiled derivatives); where it does not converge its last
       feasible T is only an upper bound, as is n_guess if no feasible T came out. T* is
       the NLP model's (n_phase phases): at a fast turn the corrected model needs more.
    3. The minimum-effort maneuver in n whole wingbeats, first with the NLP's own
       quadrature from the stretched time-optimal path, then with the quadrature and
       torque corrections from that optimum (n + 1, n + 3, n + 7, n + 15 while that has no
       solution, each from the last optimum found); where that leaves a gap between the most
       wingbeats without a solution and the fewest with one, bisected, each try stretched
       from the shortest solution, so that one wingbeat less had none.
    4. Where T* is not a converged minimum, before 3: fewer wingbeats with the NLP's own
       quadrature (quick), each started from the last maneuver found, in steps of 20 % of n
       halved after each failure down to one; n is then the fewest wingbeats for which
       IPOPT found a solution, and the result says so.
    verify: check the result outside the optimiser (ocp.maneuver_verify.verify)."""
    p = problem
    p.check_hover()
    p.check_turn(man, n_max)
    lowest = max(1, math.ceil(abs(man.dyaw) / p.turn_per_beat() - 1e-9))
    N = max(n_guess, lowest)
    solves = []

    def body_states(r):  # the NLP's scaled states -> SI body states
        return r.x[:, :BODY.size] * p.scale

    while True:  # n_guess wingbeats, 1.5 times more while that has no solution
        try:
            _, r = p.solve_nlp(man, N, "effort", p.initial_guess(man, N),
                               max_iter=p.first_try_iter, correct=False)
            solves.append(nlp_stats(r, N, "effort"))
            start = (body_states(r), r.u)
            break
        except OCPError as e:
            solves.append(getattr(e, "stats", {}))
            if N >= n_max:
                raise ManeuverError(
                    f"{p.insect.name}: no {man.describe()} found in up to {n_max} "
                    f"wingbeats: {p.explain(e)}", e.result) from e
            N = min(n_max, math.ceil(1.5 * N))
    T_star, converged = float(N), False
    try:
        _, r = p.solve_nlp(man, N, "time", start, max_iter=time_iter,
                           horizon_bounds=(float(lowest), float(n_max)), T_guess=float(N))
        solves.append(nlp_stats(r, N, "time"))
        T_star, converged, path = r.T, True, (body_states(r), r.u, r.T)
    except OCPError as e:
        solves.append(getattr(e, "stats", {}))
        last = e.result
        if last is not None and last.residuals["max_violation"] < 1e-6:
            T_star, path = last.T, (body_states(last), last.u, last.T)
        else:
            path = (start[0], start[1], float(N))
    n = max(lowest, math.ceil(T_star - 1e-6))
    shorter_failed = None
    if not converged:
        # shorten with the NLP's own quadrature (quick); the corrected problem decides below
        if n < N:  # the time problem's last feasible T: check ceil(T) first
            try:
                _, r = p.solve_nlp(man, n, "effort", resample(*path, n),
                                   max_iter=p.first_try_iter, correct=False)
                solves.append(nlp_stats(r, n, "effort"))
                path = (body_states(r), r.u, float(n))
            except OCPError as e:
                solves.append(getattr(e, "stats", {}))
                n, path = N, (start[0], start[1], float(N))
        step, failed = max(1, round(0.2 * n)), lowest - 1  # failed: the most that had none
        while n - 1 > failed:
            m = max(failed + 1, n - step)
            try:
                _, r = p.solve_nlp(man, m, "effort", resample(*path, m),
                                   max_iter=p.first_try_iter, correct=False)
                solves.append(nlp_stats(r, m, "effort"))
                path, n = (body_states(r), r.u, float(m)), m
            except OCPError as e:
                solves.append(getattr(e, "stats", {}))
                failed, step = m, max(1, step // 2)
        shorter_failed = n - 1 == failed

    def corrected(n, path, uncorrected_first):
        """The corrected minimum-effort maneuver in n wingbeats from a path stretched to n:
        first the NLP's own quadrature from it, then the corrections from that optimum (a
        corrected solve started that close converges in tens of iterations; one that takes
        more is at the edge, where another n is the quicker answer). A failure carries the
        path reached (e.path), the next try's start."""
        start = resample(*path, n)
        if uncorrected_first:
            _, r = p.solve_nlp(man, n, "effort", start, max_iter=p.first_try_iter,
                               correct=False)
            solves.append(nlp_stats(r, n, "effort"))
            start = (body_states(r), r.u)
            path = (*start, float(n))  # a feasible start for the next n if this one fails
        try:
            _, r = p.solve_nlp(man, n, "effort", start, max_iter=p.first_try_iter)
        except OCPError as e:
            e.path = path
            raise
        return p.result(man, n, r, "effort", [nlp_stats(r, n, "effort")])

    # the corrected problem; 1, 3, 7, 15 wingbeats more while it has no solution (at the
    # edge the reference model can need several more than the NLP's own quadrature)
    first_n, tries = n, [n + k for k in (0, 1, 3, 7, 15) if n + k <= n_max]
    failed = first_n - 1  # the most wingbeats tried without a solution
    for i, n in enumerate(tries):
        try:
            best = corrected(n, path, converged)
            break
        except OCPError as e:
            solves.append(getattr(e, "stats", {}))
            path = getattr(e, "path", path)
            if i == len(tries) - 1:
                raise ManeuverError(
                    f"{p.insect.name}: no {man.describe()} found in {first_n} to {n} "
                    f"wingbeats with the {p.n_reference}-phase correction: "
                    f"{p.explain(e)}", e.result) from e
            shorter_failed, failed = True, n
    # a gap between the last failure and the solution: bisect it, each try from the shortest
    # solution so far, so that n is within one wingbeat of the fewest that have one
    while n - failed > 1:
        m = (n + failed) // 2
        try:
            best = corrected(m, (best.x, best.z, float(n)), uncorrected_first=False)
            n = m
        except OCPError as e:
            solves.append(getattr(e, "stats", {}))
            failed = m
    if verify:
        verify_result(p, best)
    best.solves = solves + best.solves
    best.minimum_time = {
        "n_beats": n, "duration_s": n / p.frequency,
        "time_problem_converged": converged,
        "minimum_time_beats": T_star if converged else None,
        "minimum_time_s": T_star / p.frequency if converged else None,
        "time_upper_bound_beats": None if converged else T_star,
        "control_intervals": N, "hover_torque_ratio": p.hover_torque_ratio,
        "one_wingbeat_less": ("excluded by T*" if converged and n == first_n else
                              "no solution found" if shorter_failed else "not tried"),
        "definition": "T*: the least horizon of the averaged model with the controls held "
                      "over N equal intervals; flown in n = ceil(T*) whole wingbeats (or the "
                      "next n that has a solution) at minimum effort; where T* did not "
                      "converge, n is the fewest wingbeats with a solution found counting "
                      "down",
    }
    return best
