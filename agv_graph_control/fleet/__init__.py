"""N AGVs on a guide-path graph with lifelong transport orders (docs/fleet_design.md).

`layout` (stations, one-way lanes, routing tables, refusals), `orders` (the order stream and
assignment), `simulator` (the common simulator, the `FleetMethod` interface and the method
registry `METHODS`), and the methods: `field_method` (junction regions with the Y-graph
navigation function, lanes with a following field, acyclic route reservations) and the peers.
"""

from .layout import FleetLayout, FleetLimits, LayoutError
from .orders import OrderBook, OrderError, OrderSpec, parse_orders
from .simulator import (METHODS, Command, FleetMethod, FleetMethodError, FleetResult,
                        FleetSettings, FleetState, Perturbation, PositionIndex, Simulator,
                        make_method, register_method, simulate)

__all__ = ["FleetLayout", "FleetLimits", "LayoutError", "OrderBook", "OrderError", "OrderSpec",
           "parse_orders", "METHODS", "Command", "FleetMethod", "FleetMethodError",
           "FleetResult", "FleetSettings", "FleetState", "Perturbation", "PositionIndex",
           "Simulator", "make_method", "register_method", "simulate"]
