"""The embedded ObjectNav simulator: procedural and RoboTHOR-approximate scenes behind an
AI2-THOR-compatible controller (`EmbeddedController`)."""

from objnav_data.sim.controller import ACTIONS, EmbeddedController, Event, SimulatorError

__all__ = ["ACTIONS", "EmbeddedController", "Event", "SimulatorError"]
