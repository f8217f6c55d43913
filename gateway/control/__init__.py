"""The control core: the paper's MPC on the feedback-linearised model and the Σ map back to rates
and thrust. Pure: no I/O, no clock, no threads; every call takes ``now`` from its caller."""

from gateway.control.cascade import CascadeGains, FleetCascade
from gateway.control.controller import CONTROLLER_KINDS, Controller, FleetController, FleetLaw, fleet_law
from gateway.control.errors import ControlConfigError, TuningRejected
from gateway.control.setpoints import Estimate, FleetEstimate, FleetSetpoints, Setpoint
from gateway.control.sigma import SigmaSingular
from gateway.control.trajectory import FigureEight, Reference, ReferencePoint
from gateway.control.tuning import Tuning, default_tuning, paper_tuning, preset
from gateway.control.vehicle import ThrustCurve, VehicleParams

__all__ = [
    "CONTROLLER_KINDS",
    "CascadeGains",
    "ControlConfigError",
    "Controller",
    "Estimate",
    "FigureEight",
    "FleetCascade",
    "FleetController",
    "FleetEstimate",
    "FleetLaw",
    "FleetSetpoints",
    "Reference",
    "ReferencePoint",
    "Setpoint",
    "SigmaSingular",
    "ThrustCurve",
    "Tuning",
    "TuningRejected",
    "VehicleParams",
    "default_tuning",
    "fleet_law",
    "paper_tuning",
    "preset",
]
