"""Oxygen storage and transport robots (the paper's "Storing oxygen"): ``fvsolver design``.

:mod:`.physics` the diffusion, pump and tank formulas; :mod:`.transport` the transport
robots' constraints and optimum; :mod:`.report` every estimate of the section and the paper's
numbers beside them; :mod:`.figures` its three figures; :mod:`.config` the case file.
"""

from .config import DesignCase, design_case_from_dict, load_design_case
from .report import DesignResult, run_design

__all__ = ["DesignCase", "DesignResult", "design_case_from_dict", "load_design_case",
           "run_design"]
