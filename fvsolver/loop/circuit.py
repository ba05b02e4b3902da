"""The vessel circuit of the circulation loop: the segments blood passes through in one loop,
each with its transit time and hematocrit.

One average loop of period T (blood volume / cardiac output, ~60 s) starts as blood leaves a
lung capillary and goes through

    small pulmonary veins (orders 1 .. k, growing)   -> large arterial side (pulmonary veins,
    heart, large arteries)  -> small systemic arteries (orders k .. 1)  -> body capillary
    -> small systemic veins (orders 1 .. k)  -> large venous side (large veins, heart,
    pulmonary arteries)  -> small pulmonary arteries (orders k .. 1)  -> [lung capillary]

The small vessels of every part are the Strahler orders of Huang et al. 1996's human
pulmonary trees (``data/huang1996_pulmonary.csv``; both lungs: twice the per-lung count N),
taken as representative of small vessels everywhere (the paper's choice); an order is small
when its diameter is below ``small_diameter``.  Each order's mean speed follows from flow
conservation, N (pi/4) d^2 v = Q = V_blood / T, so its transit time is L / v.  The body
capillary has its own diameter and transit time; the lung capillary's time belongs to T but
is not modelled (the loop's boundary condition is the blood leaving it).  The large vessels
take the rest of T, split 1 : ``venous_ratio`` between the arterial and venous sides.

Hematocrit: the Pries formula h(d) in small vessels and the capillary, h_full in large ones.
Cells and plasma move at (paper, appendix "Flow of Plasma and Cells")

    v = (1 - h) v_p + h v_c,   v_c / v_p = ((1 - h)/h) / ((1 - h_full)/h_full)
    =>  h v_c = h_full v,   (1 - h) v_p = (1 - h_full) v,

so the cells' speed over the mean speed is rho = v_c / v = h_full / h (1.33 in the capillary).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from importlib import resources

from ..oxygen.blood import pries_hematocrit

PARTS = ("small pulmonary veins", "large arterial side", "small systemic arteries",
         "body capillary", "small systemic veins", "large venous side",
         "small pulmonary arteries")


@dataclass(frozen=True)
class Order:
    """One Strahler order of a pulmonary tree (Huang 1996): diameter and length [m], number
    of vessels in one lung."""

    tree: str  # "artery" | "vein"
    order: int
    diameter: float
    length: float
    count_one_lung: float


@dataclass(frozen=True)
class Segment:
    """One stretch of the loop.  ``blood_time`` = L / v [s] at the mean speed v;
    ``hematocrit`` the tube hematocrit h; ``diameter`` None for the lumped large vessels."""

    name: str
    part: str
    blood_time: float
    hematocrit: float
    diameter: float | None = None
    length: float | None = None
    capillary: bool = False  # tissue (Krogh cylinder) around it
    tissue_scale: float = 1.0  # the tissue's demand over tissue.power_max (a body bed's)
    bed: str | None = None  # the body bed it belongs to (:mod:`.body`), None: shared

    def cell_speed_ratio(self, h_full: float) -> float:
        """rho = v_c / v = h_full / h."""
        return h_full / self.hematocrit


def huang_orders() -> list[Order]:
    """The pulmonary trees shipped with the package (source note in the file's header)."""
    text = resources.files(__package__).joinpath("data/huang1996_pulmonary.csv").read_text()
    rows = csv.DictReader(line for line in text.splitlines() if not line.startswith("#"))
    return [Order(r["tree"], int(r["order"]), float(r["diameter_mm"]) * 1e-3,
                  float(r["length_mm"]) * 1e-3, float(r["n_one_lung"])) for r in rows]


def order_blood_time(o: Order, flow_rate: float, lungs: int = 2) -> float:
    """L / v with v = Q / (N pi d^2 / 4), N = ``lungs`` x the per-lung count."""
    area = lungs * o.count_one_lung * math.pi * o.diameter ** 2 / 4
    return o.length * area / flow_rate


def build_circuit(cfg, h_full: float, blood_volume: float) -> list[Segment]:
    """The segments of one loop in the order blood meets them (module docstring).  ``cfg``
    is the [loop] section (period, small_diameter, capillary_diameter, capillary_time,
    lung_capillary_time, venous_ratio)."""
    Q = blood_volume / cfg.period
    orders = huang_orders()
    small = {t: sorted((o for o in orders if o.tree == t and o.diameter < cfg.small_diameter),
                       key=lambda o: o.order) for t in ("artery", "vein")}

    def tree(tree_name: str, part: str, growing: bool) -> list[Segment]:
        seq = small[tree_name] if growing else small[tree_name][::-1]
        return [Segment(f"{part}, order {o.order}", part, order_blood_time(o, Q),
                        pries_hematocrit(o.diameter, h_full), o.diameter, o.length)
                for o in seq]

    capillary = Segment("body capillary", PARTS[3], cfg.capillary_time,
                        pries_hematocrit(cfg.capillary_diameter, h_full),
                        cfg.capillary_diameter, cfg.capillary_length, capillary=True)
    parts = [tree("vein", PARTS[0], True), None, tree("artery", PARTS[2], False), [capillary],
             tree("vein", PARTS[4], True), None, tree("artery", PARTS[6], False)]
    small_time = sum(s.blood_time for p in parts if p for s in p)
    large = cfg.period - cfg.lung_capillary_time - small_time
    if large <= 0:
        raise ValueError(f"the small vessels and capillaries take {small_time:.3g} s, more "
                         f"than loop.period {cfg.period:.3g} s")
    arterial = large / (1 + cfg.venous_ratio)
    parts[1] = [Segment(PARTS[1], PARTS[1], arterial, h_full)]
    parts[5] = [Segment(PARTS[5], PARTS[5], large - arterial, h_full)]
    return [s for p in parts for s in p]


def venous_time_to(diameter: float, small_diameter: float, flow_rate: float) -> float:
    """Blood time from the start of the large venous side to where the systemic veins reach
    ``diameter``: the Huang vein orders with small_diameter <= d < diameter, in series."""
    return sum(order_blood_time(o, flow_rate) for o in huang_orders()
               if o.tree == "vein" and small_diameter <= o.diameter < diameter)
