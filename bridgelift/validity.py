"""Where the paper's model leaves its physics, as a run goes: a plain check shared by runs and the reference.

No hydraulic model here (eq. 12 or the swapped ones) has cavitation, so nothing keeps the
chamber pressure p1 above vacuum; and p2 is constant, so once the block is past upright
(gravity pulls it on over) the cylinder must hold it back with F_n < 0, which drives p1 down
towards and below vacuum. Results in either region are the equations' answer, not the
machine's.
"""
from math import degrees

from .mechanics import multibody


class _Region:
    __slots__ = ("first", "duration", "last", "extreme")

    def __init__(self):
        self.first = self.last = self.extreme = None  # [s], [s], lowest value inside
        self.duration = 0.0  # [s], summed over the output intervals spent inside


class RegionCheck:
    """Fed (t, p1, psi, phi) [s, Pa, rad, rad] at every output point; says when and how long
    the run was outside the model's physics."""

    def __init__(self, p):
        self.p = p
        self.regions = {"p1_negative": _Region(), "past_upright": _Region()}

    def update(self, t, p1, psi, phi):
        """Account for the output point at time t [s]."""
        for key, value, inside in (("p1_negative", p1, p1 < 0.0),
                                   ("past_upright", psi, multibody.past_upright(phi, psi, self.p))):
            r = self.regions[key]
            if not inside:
                r.last = None
                continue
            if r.first is None:
                r.first, r.extreme = t, value
            if r.last is not None:
                r.duration += t - r.last
            r.last, r.extreme = t, min(r.extreme, value)

    def findings(self):
        """{key: {"first": s, "duration": s, "extreme": value}} for each region the run entered."""
        return {key: {"first": r.first, "duration": r.duration, "extreme": r.extreme}
                for key, r in self.regions.items() if r.first is not None}

    def messages(self, hydraulics="hydraulics", mechanics="mechanics"):
        """One warning per region entered, naming the variables (by instance) and the times."""
        out = []
        for key, f in self.findings().items():
            if key == "p1_negative":
                out.append(f"{hydraulics}.p1 < 0 (below vacuum) from t={f['first']:g} s, "
                           f"{f['duration']:.3g} s in all, down to {f['extreme'] / 1e6:.3g} MPa: "
                           f"outside the model's physics (no hydraulic model here has cavitation)")
            else:
                upright = degrees(multibody.psi_upright(0.0, self.p))
                out.append(f"{mechanics}.psi past upright (the block's centre of mass beyond hinge E: psi "
                           f"below {upright:.1f} deg at zero pitch) from t={f['first']:g} s, "
                           f"{f['duration']:.3g} s in all, lowest psi {degrees(f['extreme']):.1f} deg: "
                           f"gravity pulls the block over, the cylinder must "
                           f"hold it back (F_n < 0) and, with constant p2, that drives p1 towards vacuum")
        return out
