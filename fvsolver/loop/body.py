"""The body as parallel paths: the loop's circuit split into organ beds between the large
arteries and the large veins (``[body]`` of a loop case; docs/loop.md, "Parallel body paths").

Blood leaves the lung at c_lung and passes the shared arterial side (the small pulmonary
veins, heart and large arteries), then divides among the beds (``data/body_beds.csv``: each
bed's share f_b of the cardiac output Q, its regional blood volume v_b V_blood, its resting O2
consumption M_b, where its blood goes).  A bed fed from the aorta is its arterial approach (its
own larger arteries a_b, then the loop's small systemic arteries) and the bed proper (a
capillary of the loop's transit time with the bed's tissue demand, the small systemic veins,
its own larger veins b_b), which carries the bed's whole flow F_b = f_b + the flows of the
beds draining into it (the portal organs' into the liver, mixed with the hepatic artery's
blood at the capillary entrance).  The bed's volume fixes its own vessels' times, with
a_b : b_b = 1 : loop.venous_ratio and t_sa, t_c, t_sv the loop's small-artery, capillary and
small-vein times:

    v_b T = f_b (a_b + t_sa) + F_b (t_c + t_sv + b_b).

Each bed's blood joins a large vein (ivc, svc; the heart's the coronary sinus), where it mixes
with the others of that vein; the veins run ``vena_cava_share`` of the shared venous time
and mix in the right heart, whose blood passes the rest of the shared venous side and the
small pulmonary arteries back to the lung.  The shared large-vessel time is what the beds
leave of the loop's period, T - t_lung - t_small pulmonary - sum_b v_b T (the flow-weighted
mean transit is V / Q: the central volume principle), split 1 : venous_ratio.  A table of one
bed with f = 1 and no demand of its own is today's loop, its arterial and venous sides each
cut in two.

Mixing is flow-weighted in what the blood carries, sum_i q_i G(c_i) = (sum_i q_i) G(c) with the
loop's G (plasma and cells by their own fluxes), solved for c.  A bed's tissue demand is the
loop's Krogh cylinder scaled so that, without robots, it takes M_b (fixed-point iteration on
the scale; the loop's c_t keeps the Michaelis-Menten shape).  Robots ride the cells: a robot
takes a path per circuit with the probability of its flow share (independently of the last,
the paper's Markov assumption), so the robots' density per unit blood volume flowing is the
same everywhere, N / (T_r Q) with T_r their mean circuit time.  Each stretch is integrated by
:func:`~.model.solve_scenario` from its start; the whole closes

    Q [G(c_lung) - G(c_return)] = robots' uptake + tissue uptake     (checked, every run).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

from ..errors import CaseError
from ..params import fraction, param, positive
from .circuit import PARTS, Segment
from .model import blood_content

VEINS = ("ivc", "svc", "coronary")
ML_O2 = 101325.0 / (8.314462618 * 273.15) * 6.02214076e23 * 1e-6  # molecules per ml (STP)
BALANCE_TOL = 1e-8


def _names(key, value) -> tuple:
    seq = value if isinstance(value, (list, tuple)) else [value]
    if not all(isinstance(v, str) and v for v in seq):
        raise CaseError(key, f"must be a list of bed names (got {value!r})")
    return tuple(seq)


def _caps(key, value) -> tuple:
    if not isinstance(value, dict) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0
            for v in value.values()):
        raise CaseError(key, f"must be a table of bed = power cap in W > 0 (got {value!r})")
    return tuple((str(k), float(v)) for k, v in value.items())


@dataclass(frozen=True)
class BodyConfig:
    beds: str = param("reference", None, "the organ beds: 'reference' (the shipped table, "
                      "fvsolver/loop/data/body_beds.csv) or a CSV file of that form, relative "
                      "to the case file")
    vena_cava_share: float = param(0.75, fraction, "share of the shared venous time in the "
                                   "venae cavae, before the right heart mixes them (ICRP 89: "
                                   "large veins over large veins, right heart and pulmonary "
                                   "arteries)")
    threshold: float = param(100e-12, positive, "power threshold [W]: robots below it, and "
                             "the robot number keeping it on every path")
    active_in: tuple = param((), None, "bed names: for each, robots using power only in that "
                             "bed (its approach and bed proper)", parse=_names)
    caps: tuple = param((), None, "a table bed = W: robots everywhere, their power capped in "
                        "those beds (one more scenario per robot number)", parse=_caps)


@dataclass(frozen=True)
class Bed:
    name: str
    arterial_fraction: float  # f_b of the cardiac output, from the aorta
    blood_volume_fraction: float  # v_b
    o2_ml_min: float | None  # M_b at rest (None: the loop's tissue, unscaled)
    drains_to: str  # "veins" or a bed name
    vein: str  # ivc | svc | coronary ("" when it drains into a bed)


def read_beds(spec: str, base: str = ".") -> list[Bed]:
    """The beds of ``spec`` ('reference' or a CSV path relative to ``base``), checked."""
    if spec == "reference":
        text = resources.files(__package__).joinpath("data/body_beds.csv").read_text()
        where = "body_beds.csv"
    else:
        path = Path(base) / spec
        if not path.is_file():
            raise CaseError("body.beds", f"no file {path}")
        text, where = path.read_text(), path.name
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    beds = []
    for i, row in enumerate(csv.DictReader(lines), start=2):
        try:
            o2 = row["o2_ml_min"].strip()
            beds.append(Bed(row["name"].strip(), float(row["arterial_fraction"]),
                            float(row["blood_volume_fraction"]), float(o2) if o2 else None,
                            row["drains_to"].strip(), (row.get("vein") or "").strip()))
        except (KeyError, ValueError, AttributeError) as err:
            raise CaseError("body.beds", f"{where}, row {i}: {err}") from None
    _check_beds(beds, where)
    return beds


def _check_beds(beds: list[Bed], where: str) -> None:
    names = [b.name for b in beds]
    if not beds or len(set(names)) != len(names):
        raise CaseError("body.beds", f"{where}: needs beds with distinct names")
    for b in beds:
        if not (0 <= b.arterial_fraction <= 1 and 0 < b.blood_volume_fraction < 1):
            raise CaseError("body.beds", f"{where}, bed {b.name}: fractions must be in [0, 1]")
        if b.o2_ml_min is not None and b.o2_ml_min < 0:
            raise CaseError("body.beds", f"{where}, bed {b.name}: o2_ml_min must be >= 0")
        if b.drains_to == "veins" and b.vein not in VEINS:
            raise CaseError("body.beds", f"{where}, bed {b.name}: vein must be one of "
                            f"{', '.join(VEINS)}")
        if b.drains_to != "veins" and b.drains_to not in names:
            raise CaseError("body.beds", f"{where}, bed {b.name}: drains_to names no bed "
                            f"({b.drains_to!r})")
    total = sum(b.arterial_fraction for b in beds)
    if abs(total - 1) > 1e-6:
        raise CaseError("body.beds", f"{where}: the arterial fractions sum to {total:.6g}, "
                        "not 1")
    if sum(b.blood_volume_fraction for b in beds) >= 1:
        raise CaseError("body.beds", f"{where}: the beds hold all the blood (nothing left "
                        "for the heart, lungs and large vessels)")
    _order(beds)  # refuses a cycle


def _order(beds: list[Bed]) -> list[Bed]:
    """Beds with the ones draining into a bed before it (a cycle refused)."""
    by = {b.name: b for b in beds}
    done, out = set(), []

    def visit(b, stack):
        if b.name in done:
            return
        if b.name in stack:
            raise CaseError("body.beds", f"bed {b.name} drains into itself through "
                            f"{' -> '.join(stack)}")
        for u in beds:
            if u.drains_to == b.name:
                visit(u, stack + (b.name,))
        done.add(b.name)
        out.append(b)

    for b in beds:
        visit(b, ())
    return [by[b.name] for b in out]


@dataclass(frozen=True)
class BodyPath:
    """A robot's way through one circuit: the beds in turn, the vein it joins, its share."""

    name: str
    beds: tuple  # bed names, first the one fed from the aorta
    vein: str
    share: float  # of the cardiac output (and of the robots' circuits)


@dataclass
class Body:
    """The circuit of parallel beds (module docstring), built once per case."""

    beds: list  # Bed, in flow order (a bed after those draining into it)
    flow: dict  # bed -> F_b, the share of Q through its capillary
    shared_arterial: list
    approach: dict  # bed -> segments (beds fed from the aorta)
    proper: dict  # bed -> segments (tissue_scale set by :func:`calibrate`)
    veins: dict  # ivc / svc -> segments; coronary -> []
    vein_flow: dict  # vein -> share of Q
    common: list
    paths: list  # BodyPath
    lung_time: float
    scales: dict  # bed -> tissue demand over tissue.power_max


def build_body(case, segments: list[Segment], beds: list[Bed]) -> Body:
    """The beds between the loop's small vessels (``segments``: the loop's circuit)."""
    lp, h = case.loop, case.oxygen.hematocrit_systemic
    T, r = lp.period, lp.venous_ratio
    part = {p: [s for s in segments if s.part == p] for p in PARTS}
    t_sa = sum(s.blood_time for s in part[PARTS[2]])
    cap = part[PARTS[3]][0]
    t_sv = sum(s.blood_time for s in part[PARTS[4]])
    order = _order(beds)
    flow, approach, proper = {}, {}, {}
    for b in order:
        F = b.arterial_fraction + sum(flow[u.name] for u in beds if u.drains_to == b.name)
        flow[b.name] = F
        own = (b.blood_volume_fraction * T - b.arterial_fraction * t_sa
               - F * (cap.blood_time + t_sv)) / (b.arterial_fraction / r + F)
        if own < 0:
            raise CaseError("body.beds", f"bed {b.name}: its blood volume "
                            f"({b.blood_volume_fraction:g} of the blood) is less than its "
                            "flow fills in the loop's small vessels and capillary")
        named = [replace(s, name=f"{b.name}: {s.name}", bed=b.name) for s in part[PARTS[2]]]
        if b.arterial_fraction > 0:
            approach[b.name] = _nonzero([Segment(f"{b.name} arteries", PARTS[1], own / r, h,
                                                 bed=b.name)] + named)
        proper[b.name] = _nonzero(
            [replace(cap, name=f"{b.name} capillary", bed=b.name)]
            + [replace(s, name=f"{b.name}: {s.name}", bed=b.name) for s in part[PARTS[4]]]
            + [Segment(f"{b.name} veins", PARTS[5], own, h, bed=b.name)])
    pulmonary = sum(s.blood_time for p in (PARTS[0], PARTS[6]) for s in part[p])
    shared = T - lp.lung_capillary_time - pulmonary - sum(b.blood_volume_fraction * T
                                                           for b in beds)
    if shared <= 0:
        raise CaseError("body.beds", f"the beds and small vessels take {T - shared:.3g} s "
                        f"of loop.period {T:g} s: nothing is left for the large vessels")
    arterial, venous = shared / (1 + r), shared * r / (1 + r)
    vein_flow = {v: sum(flow[b.name] for b in beds if b.drains_to == "veins" and b.vein == v)
                 for v in VEINS}
    share = case.body.vena_cava_share
    cava = share * venous / max(1 - vein_flow["coronary"], 1e-300)  # its volume, this flow
    veins = {v: _nonzero([Segment(v, PARTS[5], cava, h)]) if v != "coronary" else []
             for v in VEINS}
    common = _nonzero([Segment("right heart and pulmonary arteries", PARTS[5],
                               (1 - share) * venous, h)] + part[PARTS[6]])
    paths = []
    for b in beds:
        if b.arterial_fraction > 0:
            chain = [b]
            while chain[-1].drains_to != "veins":
                chain.append(next(u for u in beds if u.name == chain[-1].drains_to))
            paths.append(BodyPath(" > ".join(x.name for x in chain), tuple(x.name for x in chain),
                              chain[-1].vein, b.arterial_fraction))
    return Body(order, flow, _nonzero(part[PARTS[0]] + [Segment(PARTS[1], PARTS[1], arterial,
                                                                h)]),
                approach, proper, veins, vein_flow, common, paths, lp.lung_capillary_time,
                {b.name: 1.0 for b in beds})


def _nonzero(segments):
    return [s for s in segments if s.blood_time > 0]


def mix(case, parts) -> float:
    """The plasma c of blood mixed from ``parts`` = [(flow, c), ...]: sum q G(c_i) =
    (sum q) G(c), G the loop's carriage (:meth:`~fvsolver.oxygen.blood.RedCells.plasma`)."""
    parts = [(q, c) for q, c in parts if q > 0]
    if len(parts) == 1:
        return parts[0][1]
    blood = blood_content(case)
    total = sum(q for q, _ in parts)
    return blood.plasma(sum(q * float(blood.F(c)) for q, c in parts) / total)
