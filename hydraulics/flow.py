"""Pump flow Q1(t) [m^3/s] as a profile: a piecewise-linear table, or ramp up - hold - ramp down.

The pressure law is the paper's eq. (12) with Q1 a known function of time:

    dp1/dt = E_o / (V01 + A1 x_cy) * (Q1(t) - A1 dS/dt)

A table is a sequence of (time [s], flow [m^3/s]) points, times non-decreasing. Between points
Q1 is linear in t; before the first point and after the last it holds the end value. Two
points at the same time make a step: from that time on the second value applies.

FMI 2.0 has no array parameters, so the table travels as text, the String parameter
`Q1_table`: "t0 Q0; t1 Q1; ...", rows separated by ';' or line breaks, the two numbers of a
row by blanks or a comma. An empty table selects the ramp-hold-ramp shortcut, built from Q1,
t_ramp_up, t_hold and t_ramp_down (`ramp_hold_ramp`); a non-empty table wins and the shortcut
parameters (Q1 included) are ignored.

Standard library only: this code runs inside the FMUs.
"""
from bisect import bisect_right
from functools import lru_cache
from math import isfinite

from . import chamber

#: Parameters of the profile, in addition to chamber.PARAMETERS (which holds Q1, the shortcut's peak).
PARAMETERS = ("Q1_table", "t_ramp_up", "t_hold", "t_ramp_down")

#: Shown in every error about a table, so that the fix is at hand.
TABLE_EXAMPLE = "0 0; 2 5.1e-4; 18 5.1e-4; 20 0"


class ProfileError(ValueError):
    """A flow profile that cannot be used; the message names the parameter and what was expected."""


def parse_table(text, name="Q1_table"):
    """The points ((t [s], Q1 [m^3/s]), ...) of table `text`; () for an empty or blank text.

    Raises ProfileError naming parameter `name`, the row and what was expected when a row is
    not two finite numbers, when times decrease, or when more than two points share a time.
    """
    if not isinstance(text, str):
        raise ProfileError(f"{name}: expected a string 'time flow; time flow; ...', "
                           f"got {type(text).__name__} {text!r}")
    points = []
    rows = [row.strip() for row in text.replace("\n", ";").split(";")]
    for number, row in enumerate(rows, 1):
        if not row:
            continue  # a trailing ';' or an empty line
        where = f"{name}: row {number} {row!r}"
        fields = row.replace(",", " ").split()
        if len(fields) != 2:
            raise ProfileError(f"{where}: expected two numbers 'time flow' (time [s], flow [m^3/s]), "
                               f"got {len(fields)} field{'' if len(fields) == 1 else 's'}; "
                               f"example: {TABLE_EXAMPLE!r}")
        try:
            t, q = float(fields[0]), float(fields[1])
        except ValueError:
            raise ProfileError(f"{where}: expected two numbers 'time flow' (time [s], flow [m^3/s]); "
                               f"example: {TABLE_EXAMPLE!r}") from None
        if not (isfinite(t) and isfinite(q)):
            raise ProfileError(f"{where}: time and flow must be finite numbers")
        if points and t < points[-1][0]:
            raise ProfileError(f"{where}: time {t!r} s is before the previous row's {points[-1][0]!r} s; "
                               f"times must not decrease")
        if len(points) >= 2 and points[-2][0] == t:
            raise ProfileError(f"{where}: a third point at time {t!r} s; at most two rows may share a "
                               f"time (a step from the first flow to the second)")
        points.append((t, q))
    return tuple(points)


def format_table(points):
    """Text of a table in the form parse_table reads ("t0 Q0; t1 Q1; ...")."""
    return "; ".join(f"{t!r} {q!r}" for t, q in points)


def ramp_hold_ramp(Q1, t_ramp_up, t_hold, t_ramp_down):
    """Table of the operator's shape: Q1 [m^3/s] from 0 over t_ramp_up [s], held t_hold [s], to 0 over t_ramp_down [s].

    Starts at t = 0 s. t_ramp_up = 0 starts at full flow. t_hold = 0 holds Q1 to the end of the
    run (there is no ramp down; a triangle needs a table). With t_hold > 0 and t_ramp_down = 0
    the flow stops at once at t_ramp_up + t_hold. Raises ProfileError for a negative or
    non-finite duration, and for t_ramp_down > 0 with t_hold = 0 (the ramp down would never come).
    """
    for name, value in (("t_ramp_up", t_ramp_up), ("t_hold", t_hold), ("t_ramp_down", t_ramp_down)):
        if not (isfinite(value) and value >= 0.0):
            raise ProfileError(f"{name}: expected a duration >= 0 s, got {value!r}")
    if t_hold == 0.0 and t_ramp_down > 0.0:
        raise ProfileError(f"t_ramp_down = {t_ramp_down!r} s has no effect with t_hold = 0 s, which "
                           f"holds Q1 to the end of the run; set t_hold > 0, or give Q1_table "
                           f"(e.g. {TABLE_EXAMPLE!r})")
    points = [(0.0, 0.0), (t_ramp_up, Q1)] if t_ramp_up > 0.0 else [(0.0, Q1)]
    if t_hold > 0.0:
        t_stop = t_ramp_up + t_hold
        points += [(t_stop, Q1), (t_stop + t_ramp_down, 0.0)]
    return tuple(points)


def evaluate(points, t):
    """Q1 [m^3/s] of table `points` at time t [s]: linear between points, end values held outside."""
    i = bisect_right(points, t, key=_time)
    if i == 0:
        return points[0][1]
    if i == len(points):
        return points[-1][1]
    (t0, q0), (t1, q1) = points[i - 1], points[i]
    return q0 + (q1 - q0) * ((t - t0) / (t1 - t0))


def constant_over(points, t0, t1):
    """Q1 [m^3/s] of table `points` if it is constant over [t0, t1] [s] (no change of value
    inside), else None."""
    i = bisect_right(points, t0, key=_time)  # points[:i] are at or before t0
    if i < len(points) and points[i][0] < t1:
        return None  # a point inside the interval: the slope may change there
    if 0 < i < len(points) and points[i - 1][1] != points[i][1]:
        return None  # on a ramp
    return evaluate(points, t0)


def constant_inflow(t0, t1, p):
    """Q1 [m^3/s] of the profile if it is constant over [t0, t1] [s] (a hold), else None."""
    return constant_over(profile(p), t0, t1)


def _time(point):
    return point[0]


@lru_cache(maxsize=64)
def _profile(table, Q1, t_ramp_up, t_hold, t_ramp_down):
    points = parse_table(table)
    return points if points else ramp_hold_ramp(Q1, t_ramp_up, t_hold, t_ramp_down)


def profile(p):
    """Table of Q1(t) for parameters p: p["Q1_table"] if not blank, else the ramp-hold-ramp shortcut.

    Cached by the values involved (the reference and the FMU call it at every stage).
    Raises ProfileError for a malformed table or shortcut.
    """
    return _profile(p["Q1_table"], float(p["Q1"]), float(p["t_ramp_up"]), float(p["t_hold"]),
                    float(p["t_ramp_down"]))


def Q1(t, p):
    """Pump flow Q1 [m^3/s] at time t [s] for parameters p (see `profile`)."""
    return evaluate(profile(p), t)


def inflow(t, p1, p):
    """Net oil flow into the chamber [m^3/s] at t [s]: Q1(t) of the profile (p1 [Pa] does not enter)."""
    return evaluate(profile(p), t)


def p1_dot(t, p1, psi, psi_dot, p):
    """dp1/dt [Pa/s], eq. (12) with Q1 = Q1(t) of the profile; t [s], p1 [Pa], psi [rad], psi_dot [rad/s]."""
    return chamber.p1_dot(p1, psi, psi_dot, p, Q1=inflow(t, p1, p))


def check(p):
    """Raise ValueError naming the parameter unless the chamber's are usable (chamber.check) and
    the profile is well-formed (ProfileError, see `profile`)."""
    chamber.check(p)
    profile(p)
