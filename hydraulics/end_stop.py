"""End stops of the lifting cylinder at x_cy = 0 (fully retracted) and x_cy = stroke (fully
extended): a one-sided spring-damper on the penetration, with a smooth onset.

Past an end the piston presses into its stop by the penetration d (x_cy - stroke at the rod
end, -x_cy at the tail) [m]; the stop pushes it back with

    F_stop = max(0, k_stop o(d, dx_stop) + c_stop d_dot min(d / dx_stop, 1))

where o is the rounded linear law of `relief_valve.opening` (d^2 / (2 dx_stop) over the first
dx_stop, then d - dx_stop / 2). Spring and damper both set in over the band dx_stop, so the
force, and with it F_n, is continuous where the piston touches (no jump of c_stop d_dot that
the integrators and the coupling would have to step through). The max(0, ...) keeps the stop
one-sided: while the piston leaves it, the damper cannot pull it back (no adhesion).

The force acts between piston and barrel, so it is transmitted by the rod and adds to eq. (11)'s
F_n. It depends on the piston position and speed alone, that is on the inputs psi, psi_dot:
no state is added. Standard library only: runs inside the FMUs.
"""
from .relief_valve import opening

#: Parameters of the end stops (with the cylinder's `stroke` of `counterbalance`).
PARAMETERS = ("k_stop", "c_stop", "dx_stop")

#: Defaults: (value [SI], unit, description). Reasoning, at the rod end (x_cy = stroke = 0.95 m,
#: psi about 36 deg, lever dS/dpsi about -0.22 m/rad):
#: - k_stop = 1e9 N/m, about 4 times the oil column's stiffness there,
#:   E_o (A1^2 / V1 + A2^2 / V2) = 2.3e8 N/m: the stop, not the oil, ends the stroke; the 377 kN
#:   with which the overrunning block reaches it press it in by 0.9 mm. A steel stop is
#:   stiffer still (1e10 N/m and more); that would only raise the contact frequency, now
#:   sqrt(k_stop / m_eff) = 24 rad/s (3.8 Hz), 0.024 rad per 1 ms communication step.
#: - c_stop = 6e7 N s/m: a damping ratio c / (2 sqrt(k_stop m_eff)) of 0.7 for the block's
#:   inertia about hinge E seen at the piston, m_eff = (J_s + m_s n4^2) / (dS/dpsi)^2 = 1.8e6 kg:
#:   the piston settles on the stop without bouncing, like a cushioned cylinder end. At the
#:   tail end (x_cy = 0, psi 175 deg, lever 0.10 m/rad, m_eff = 8.7e6 kg) the same c_stop gives 0.3.
#: - dx_stop = 1 mm, the onset band: small against the stroke, large against the 0.1 mm
#:   a 1 ms step moves the piston at the lift's 0.1 m/s, so the onset is resolved.
DEFAULTS = {
    "k_stop": (1.0e9, "N/m", "stiffness of the cylinder's end stops (at x_cy = 0 and x_cy = stroke)"),
    "c_stop": (6.0e7, "N.s/m", "damping of the end stops (damping ratio about 0.7 at the rod end)"),
    "dx_stop": (1.0e-3, "m", "penetration over which the end stops' spring and damper set in"),
}


def force(x_cy, x_dot, p):
    """Force of the end stops on the piston [N], along F_n (positive: extending), at the piston
    position x_cy [m] and speed x_dot [m/s]: 0 within [0, stroke], pushing back past either end."""
    if x_cy > p["stroke"]:
        d, d_dot, sign = x_cy - p["stroke"], x_dot, -1.0
    elif x_cy < 0.0:
        d, d_dot, sign = -x_cy, -x_dot, 1.0
    else:
        return 0.0
    w = p["dx_stop"]
    push = p["k_stop"] * opening(d, w) + p["c_stop"] * d_dot * min(d / w, 1.0)
    return sign * push if push > 0.0 else 0.0
