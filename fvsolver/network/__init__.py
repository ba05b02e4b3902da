"""Microvascular networks: flow, hematocrit, oxygen and robot power across a network
(``fvsolver network``; docs/networks.md)."""

from .config import NetworkCase, load_network_case, network_case_from_dict
from .report import NetworkResult, print_network, read_network, run_network

__all__ = ["NetworkCase", "NetworkResult", "load_network_case", "network_case_from_dict",
           "print_network", "read_network", "run_network"]
