"""The controllers by name, with what each is: data only, so that the command line and the config offer them
without importing the controllers (each command's start, docs/benchmarks.md "Start-up"). core.control.registry
builds each of these, and adds here a controller registered later: whatever reads this dict sees it."""

__all__ = ["CONTROLLER_NAMES"]

CONTROLLER_NAMES: dict[str, str] = {
    "cascade": "hpsctl's",
    "thesis": "the thesis's PID as published",
    "px4-uuv-pd": "PX4's UUV PD",
}
