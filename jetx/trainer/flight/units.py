"""Unit constants shared by the features and the oracles.

They live here (not in `oracles`) only so that `features` and `oracles` can both import them without an
import cycle; `jetx.trainer.flight.oracles.LENGTH_UNIT_M` re-exports the length unit, and the reasoning behind
each choice is written out in the docstring of `jetx.trainer.flight.oracles`.
"""

from __future__ import annotations

# Oracle length unit, metres per unit: one F-16 fuselage length (15.03 m). An F-16 at 450 kts
# (231 m/s) then covers 15.4 units per 1 s step, against about 14 in the paper's simulator, and the
# paper's constants read sensibly: separation 20 = 300 m, safe altitude 50 = 750 m, ground contact
# 0.6 = 9 m, lateral offset 10 = 150 m. See jetx.trainer.flight.oracles for the full argument.
LENGTH_UNIT_M: float = 15.0

# Thrust unit of the features, newtons per unit (kN): keeps the Land oracle's thrust terms O(1).
THRUST_UNIT_N: float = 1000.0

# Gravitational acceleration, m/s^2, as in jetx.trainer.flight.state (specific force = acc + (0, 0, G)).
G: float = 9.81
