"""Embedded, adaptive Dormand-Prince 5(4) integrator (pure Python, standard library only).

It runs inside the FMUs, where numpy is not available. One call, `integrate`, advances a
state list from t0 to exactly t1 [s]. The step-size controller keeps its proposal across
calls (the caller passes `h` back in), so in the usual co-simulation case, a 1 ms
communication step smaller than the natural internal step, a call costs one accepted step.

Error norm, controller and initial step follow scipy.integrate.RK45 (weighted RMS with
scale atol + rtol*max(|y_old|, |y_new|), safety 0.9, factor limits 0.2 .. 10,
error exponent -1/5), so tolerances mean the same thing here as in the reference solver.
"""
from functools import lru_cache
from math import sqrt

__all__ = ["integrate", "advance", "dopri_step", "initial_step", "StepSizeUnderflow"]

SAFETY = 0.9
MIN_FACTOR = 0.2
MAX_FACTOR = 10.0
#: -1/(q+1) with q = 4, the order of the embedded error estimator.
ERROR_EXPONENT = -0.2
EPS = 2.220446049250313e-16

# Dormand & Prince (1980) tableau, as in scipy.integrate._ivp.rk.RK45.
A21 = 1 / 5
A31, A32 = 3 / 40, 9 / 40
A41, A42, A43 = 44 / 45, -56 / 15, 32 / 9
A51, A52, A53, A54 = 19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729
A61, A62, A63, A64, A65 = 9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656
B1, B3, B4, B5, B6 = 35 / 384, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84
C2, C3, C4, C5 = 1 / 5, 3 / 10, 4 / 5, 8 / 9
# Difference between the 5th- and 4th-order weights (b - b_hat), stages 1..7.
E1, E3, E4, E5, E6, E7 = (-71 / 57600, 71 / 16695, -71 / 1920, 17253 / 339200,
                          -22 / 525, 1 / 40)


class StepSizeUnderflow(ArithmeticError):
    """The step size needed to meet the tolerances fell below the floating-point resolution of t."""


def _rms(values, scale):
    s = 0.0
    for v, w in zip(values, scale):
        r = v / w
        s += r * r
    return sqrt(s / len(values))


def _atol_list(atol, n):
    if isinstance(atol, (int, float)):
        return [float(atol)] * n
    atol = [float(a) for a in atol]
    if len(atol) != n:
        raise ValueError(f"atol has {len(atol)} entries for {n} states")
    return atol


def initial_step(f, t0, y0, f0, rtol, atol, order=4):
    """First trial step [s] from the local behaviour of f (Hairer, Norsett & Wanner, II.4; scipy's rule).

    f0 = f(t0, y0); atol is a list with one entry per state.
    """
    scale = [a + abs(y) * rtol for y, a in zip(y0, atol)]
    d0 = _rms(y0, scale)
    d1 = _rms(f0, scale)
    h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
    y1 = [y + h0 * k for y, k in zip(y0, f0)]
    f1 = f(t0 + h0, y1)
    d2 = _rms([b - a for a, b in zip(f0, f1)], scale) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / (order + 1))
    return min(100.0 * h0, h1)


def integrate(f, t0, y0, t1, h=None, rtol=1e-8, atol=1e-10, max_steps=1_000_000):
    """Advance dy/dt = f(t, y) from t0 to exactly t1 [s] with Dormand-Prince 5(4).

    f(t, y) takes a float and a list and returns a list of rates. h is the trial internal
    step [s] (None: chosen from f). rtol [1] is relative; atol is absolute, in the units of
    each state, either one float or one value per state. Returns
    (y1, h_next, n_accepted, n_rejected): the state at t1, the controller's proposal for the
    next call's first step [s] (not shortened by the landing on t1), and the step counts.
    Raises StepSizeUnderflow when the tolerances cannot be met, RuntimeError after
    max_steps accepted steps, and whatever f raises.
    """
    t = float(t0)
    t1 = float(t1)
    y = [float(v) for v in y0]
    n = len(y)
    if t1 < t:
        raise ValueError(f"integrate only goes forward: t1 = {t1!r} < t0 = {t!r}")
    if t1 == t or n == 0:
        return y, h, 0, 0
    return advance(f, t, y, t1, h, float(rtol), _atol_list(atol, n), max_steps)


def advance(f, t, y, t1, h, rtol, atol, max_steps=1_000_000, span=None):
    """`integrate` without its checks and conversions, for a caller that has done them once:
    t < t1 floats [s], y a non-empty list of floats, rtol a float and atol a list of floats,
    one per state. The FMUs' hot path; same arguments and result as `integrate`.

    `span` [s], if given, is t1 - t as the caller meant it (the communication step): a first
    internal step that lands on t1 is exactly that long, whatever the rounding of t1 - t,
    so that masters that pass the same step from differently rounded times get the same
    result.
    """
    t0 = t
    k1 = f(t, y)
    if h is None or not h > 0.0:
        h = initial_step(f, t, y, k1, rtol, atol)
    step = dopri_step(len(y))
    n_acc = n_rej = 0
    rejected = False  # since the last accepted step: the controller must not grow h then
    remaining = t1 - t if span is None else span
    while True:
        # Land exactly on t1 rather than leave a sliver of a step behind.
        last = h >= remaining * (1.0 - 1e-12)
        hs = remaining if last else h
        t_end = t1 if last else t + hs

        y_new, k7, err_norm = step(f, t, y, k1, hs, t_end, rtol, atol)

        if err_norm <= 1.0:  # False for NaN: a non-finite step is rejected
            # min() and max() written out: this runs once per step of every FMU.
            if err_norm == 0.0:
                factor = MAX_FACTOR
            else:
                factor = SAFETY * err_norm ** ERROR_EXPONENT
                if factor > MAX_FACTOR:
                    factor = MAX_FACTOR
            if rejected and factor > 1.0:
                factor = 1.0
            h_next = hs * factor
            if hs < h and h > h_next:
                # The step was cut short to land on t1. Its error estimate cannot speak
                # against the longer proposal h: at a small fraction of h it is dominated
                # by rounding and would shrink h for no reason. An h that is too long costs
                # one rejected step in the next call; one that is too short costs many.
                h_next = h
            h = h_next
            n_acc += 1
            rejected = False
            if last:
                return y_new, h, n_acc, n_rej
            t = t_end
            remaining = t1 - t
            y = y_new
            k1 = k7  # first same as last
            if n_acc >= max_steps:
                raise RuntimeError(f"integrate: more than {max_steps} steps between "
                                   f"t = {t0!r} and {t1!r} s")
        else:
            if err_norm == err_norm:
                factor = max(MIN_FACTOR, SAFETY * err_norm ** ERROR_EXPONENT)
            else:
                factor = MIN_FACTOR
            h = hs * factor
            n_rej += 1
            rejected = True
            if h < 10.0 * EPS * max(abs(t), abs(t1), 1e-300):
                raise StepSizeUnderflow(
                    f"step size {h:.3g} s underflowed at t = {t!r} s (integrating to {t1!r} s, "
                    f"error norm {err_norm:.3g}): the state may be diverging or not finite")


@lru_cache(maxsize=None)
def dopri_step(n):
    """One Dormand-Prince 5(4) step for n states, written out for that n.

    Returns step(f, t, y, k1, hs, t_end, rtol, atol) -> (y_new, k7, err_norm): the state at
    t_end = t + hs [s] from y (a list) and its rate k1 = f(t, y), the rate k7 there (the
    next step's k1, first same as last) and the weighted RMS norm of the error estimate,
    scaled by atol[i] + rtol * max(|y[i]|, |y_new[i]|) (NaN if a value is not finite).

    Why generated: in pure Python a comprehension over zip(y, k1, ..., k5) costs about
    2.5 times the same arithmetic on local variables, and the FMUs spend most of their time
    here. The source is made once per n from the tableau below; it is the textbook step.
    """
    idx = range(n)

    def unpack(name):  # "a0, a1, ..." as assignment targets
        return ", ".join(f"{name}{i}" for i in idx) + ("," if n == 1 else "")

    def vector(term):  # "[term(0), term(1), ...]"
        return "[" + ", ".join(term.format(i=i) for i in idx) + "]"

    stages = [  # (rate name, time of the stage, coefficient names, stage rate names)
        ("b", "t + C2 * hs", ("A21",), "a"),
        ("c", "t + C3 * hs", ("A31", "A32"), "ab"),
        ("d", "t + C4 * hs", ("A41", "A42", "A43"), "abc"),
        ("e", "t + C5 * hs", ("A51", "A52", "A53", "A54"), "abcd"),
        ("g", "t_end", ("A61", "A62", "A63", "A64", "A65"), "abcde"),
    ]
    lines = ["def step(f, t, y, k1, hs, t_end, rtol, atol):",
             f"    {unpack('y')} = y", f"    {unpack('a')} = k1", f"    {unpack('w')} = atol"]
    for rate, time, coefficients, previous in stages + [(None, None, ("B1", "B3", "B4", "B5", "B6"), "acdeg")]:
        # The tableau's coefficients times the step, once per step rather than once per state.
        lines.append(f"    {', '.join(f'h{j}' for j in range(len(coefficients)))} = "
                     f"{', '.join(f'hs * {c}' for c in coefficients)}")
        combination = "y{i} + " + " + ".join(f"h{j} * {k}{{i}}" for j, k in enumerate(previous))
        if rate is not None:
            lines.append(f"    {unpack(rate)} = f({time}, {vector(combination)})")
        else:
            lines.append(f"    y_new = {vector(combination)}")
            lines.append(f"    {unpack('z')} = y_new")
    lines.append("    k7 = f(t_end, y_new)")
    lines.append(f"    {unpack('m')} = k7")
    lines.append("    h0, h1, h2, h3, h4, h5 = hs * E1, hs * E3, hs * E4, hs * E5, hs * E6, hs * E7")
    for i in idx:
        # |y| by a comparison rather than a call of abs (the same for NaN: NaN).
        lines.append(f"    u = y{i} if y{i} >= 0.0 else -y{i}")
        lines.append(f"    v = z{i} if z{i} >= 0.0 else -z{i}")
        lines.append(f"    r{i} = (h0 * a{i} + h1 * c{i} + h2 * d{i} + h3 * e{i} + h4 * g{i} + h5 * m{i})"
                     f" / (w{i} + rtol * (u if u > v else v))")
    lines.append(f"    return y_new, k7, sqrt(({' + '.join(f'r{i} * r{i}' for i in idx)}) / {n})")
    namespace = {name: value for name, value in globals().items() if name.isupper()}
    namespace["sqrt"] = sqrt
    exec(compile("\n".join(lines), f"<dopri_step({n})>", "exec"), namespace)
    return namespace["step"]
