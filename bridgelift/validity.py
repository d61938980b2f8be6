"""Where the paper's model leaves its physics, as a run goes: a plain check shared by runs and the reference.

The single-chamber models (eq. 12 and its variants) have no cavitation, so nothing keeps the
chamber pressure p1 above vacuum; and p2 is constant, so once the block is past upright
(gravity pulls it on over) the cylinder must hold it back with F_n < 0, which drives p1 down
towards and below vacuum. Results in either region are the equations' answer, not the
machine's. The two-chamber model (HydraulicsCounterbalance) holds the block past upright with
its rod pressure p2 and has a vapour-pressure floor p_vap: for it, the check is p1 below that
floor, and past upright is within its physics (the region is still tracked, for the figures).

The single-chamber models have no end stops either: nothing keeps the piston position x_cy
within the cylinder's stroke [0, stroke], and the paper's equations go on past it (a piston
beyond the end of its cylinder). HydraulicsCounterbalance has end stops (`hydraulics.end_stop`),
so for it the piston on a stop is within its physics (tracked, not warned of).
"""
from math import degrees, pi

from bridgelift.hydraulics import counterbalance
from bridgelift.mechanics import multibody

#: Stroke [m] of the lifting cylinder for the models that have no `stroke` parameter (the
#: paper gives none): HydraulicsCounterbalance's default, the same TMM-3M cylinder.
STROKE = counterbalance.DEFAULTS["stroke"][0]


class _Region:
    """Where a run was inside one region: spells, time inside and the extreme reached."""

    __slots__ = ("first", "last", "spells", "duration", "extreme", "inside", "spans")

    def __init__(self):
        self.first = self.last = self.extreme = None  # [s], [s], (measure, t, p1, psi, phi, x_cy)
        self.spells = 0
        self.duration = 0.0  # [s]: each output point inside counts the output interval ending at it
        self.inside = False
        self.spans = []  # [first, last] output point [s] of each spell


def _beyond_upright(phi, psi, p):
    """How far [rad] the block is past upright, psi_upright(phi) - psi, on the turn nearest zero."""
    return (multibody.psi_upright(phi, p) - psi + pi) % (2 * pi) - pi


def _when(r):
    if r.spells == 1:
        return f"from t={r.first:g} s to t={r.last:g} s ({r.duration:.3g} s)"
    return f"in {r.spells} spells between t={r.first:g} s and t={r.last:g} s ({r.duration:.3g} s in all)"


class RegionCheck:
    """Fed (t, p1, psi, phi, x_cy) [s, Pa, rad, rad, m] at every output point; says when and how
    long the run was outside the model's physics.

    `floor` [Pa] is the lowest pressure the running model is valid at (None: 0, vacuum, for
    the models without one); `holds_overrun` says that the model holds the block past upright
    (a pressurized rod chamber), so that being there is no warning. `stroke` [m] is the
    cylinder's (None: STROKE); `end_stops` says that the model stops the piston at 0 and
    stroke, so that being on a stop is no warning."""

    def __init__(self, p, floor=None, holds_overrun=False, stroke=None, end_stops=False):
        self.p = p
        self.floor, self.holds_overrun = floor, holds_overrun
        self.stroke, self.end_stops = STROKE if stroke is None else stroke, end_stops
        self.regions = {"p1_negative": _Region(), "past_upright": _Region(), "past_stroke": _Region()}
        self.t_previous = None

    def update(self, t, p1, psi, phi, x_cy=None):
        """Account for the output point at time t [s] (x_cy None: the stroke is not checked)."""
        self.update_many((t,), ((p1, psi, phi, x_cy),))

    def update_many(self, times, points):
        """`update` for each (p1, psi, phi, x_cy) of `points` at the matching time of `times` [s]."""
        floor = 0.0 if self.floor is None else self.floor
        stroke, p, past_upright = self.stroke, self.p, multibody.past_upright
        inside = any(r.inside for r in self.regions.values())
        for t, (p1, psi, phi, x_cy) in zip(times, points):
            out = 0.0 if x_cy is None else max(-x_cy, x_cy - stroke)  # [m] past an end
            low, over, past = p1 < floor, out > 0.0, past_upright(phi, psi, p)
            # A point outside every region, after one outside too, changes nothing but the time.
            if low or over or past or inside:
                self._account(t, p1, psi, phi, x_cy, ((low, -p1), (past, None), (over, out)))
                inside = low or over or past
            self.t_previous = t

    def _account(self, t, p1, psi, phi, x_cy, checks):
        interval = 0.0 if self.t_previous is None else t - self.t_previous
        for r, (inside, measure) in zip(self.regions.values(), checks):
            if not inside:
                r.inside = False
                continue
            if measure is None:
                measure = _beyond_upright(phi, psi, self.p)
            if not r.inside:
                r.spells += 1
                r.inside = True
                r.spans.append([t, t])
            r.spans[-1][1] = t
            if r.first is None:
                r.first = t
            r.last = t
            r.duration += interval
            if r.extreme is None or measure > r.extreme[0]:
                r.extreme = (measure, t, p1, psi, phi, x_cy)

    def findings(self):
        """{key: {"first": s, "last": s, "spells": n, "duration": s, "extreme": value, "t_extreme": s}}
        for each region the run entered; the extreme is the lowest p1 [Pa], the largest angle
        past upright [rad] or the piston position x_cy farthest out of the stroke [m]."""
        out = {}
        for key, r in self.regions.items():
            if r.first is None:
                continue
            measure, t, p1, psi, phi, x_cy = r.extreme
            extreme = {"p1_negative": p1, "past_upright": measure, "past_stroke": x_cy}[key]
            out[key] = {"first": r.first, "last": r.last, "spells": r.spells, "duration": r.duration,
                        "extreme": extreme, "t_extreme": t, "psi": psi, "phi": phi}
        return out

    def spans(self):
        """[{"what": region, "from": s, "to": s}] for every spell inside a region (for figures)."""
        words = {"p1_negative": "p1 < 0" if self.floor is None else "p1 < p_vap", "past_upright": "past upright",
                 "past_stroke": "on an end stop" if self.end_stops else "past the stroke"}
        return [{"what": words[key], "from": a, "to": b} for key, r in self.regions.items() for a, b in r.spans]

    def messages(self, hydraulics="hydraulics", mechanics="mechanics"):
        """One warning per region entered, naming the variables (by instance), the times, the time
        spent inside and the extreme reached there."""
        out = []
        for key, f in self.findings().items():
            r = self.regions[key]
            if key == "p1_negative" and self.floor is not None:
                out.append(f"{hydraulics}.p1 < p_vap = {self.floor / 1e6:.3g} MPa (below the vapour floor) "
                           f"{_when(r)}, lowest {f['extreme'] / 1e6:.3g} MPa at t={f['t_extreme']:g} s: the "
                           f"integration undershot the model's anti-cavitation flow (a tighter tolerance "
                           f"or a smaller step)")
            elif key == "past_upright" and self.holds_overrun or key == "past_stroke" and self.end_stops:
                continue
            elif key == "past_stroke":
                end = "its tail end" if f["extreme"] < 0.0 else "full extension"
                out.append(f"{hydraulics}.x_cy outside the stroke [0, {self.stroke:g} m] {_when(r)}, farthest "
                           f"out {f['extreme']:.4g} m at t={f['t_extreme']:g} s: the piston runs on past "
                           f"{end}, outside the model's physics (this hydraulic model has no end stops; "
                           f"HydraulicsCounterbalance has them)")
            elif key == "p1_negative":
                out.append(f"{hydraulics}.p1 < 0 (below vacuum) {_when(r)}, lowest {f['extreme'] / 1e6:.3g} MPa "
                           f"at t={f['t_extreme']:g} s: outside the model's physics (this hydraulic model has no "
                           f"cavitation limit; HydraulicsCounterbalance has one)")
            else:
                limit = degrees(f["psi"] + f["extreme"])  # the upright angle on psi's own turn
                out.append(f"{mechanics}.psi past upright (the block's centre of mass beyond hinge E: psi below "
                           f"{degrees(multibody.psi_upright(0.0, self.p)):.1f} deg - phi) {_when(r)}, at most "
                           f"{degrees(f['extreme']):.1f} deg past it (psi {degrees(f['psi']):.1f} deg against "
                           f"{limit:.1f} deg at phi {degrees(f['phi']):.1f} deg, t={f['t_extreme']:g} s): "
                           f"gravity pulls the block over, the cylinder must hold it back (F_n < 0) and, "
                           f"with constant p2, that drives p1 towards vacuum")
        return out
