"""FDM re-use: putting a used JSBSim F-16 back into the state a freshly loaded one starts a flight from.

Loading an FDM (``FGFDMExec`` plus model load) costs ~4 ms; re-initialising a used one ~0.2 ms. A used FDM
would start a flight differently from a new one through exactly three pieces of state, which
`Reconditioner.run` puts back (JSBSim 1.3.3, traced in its source and confirmed bit for bit):

* the initial-condition object: its setters derive each value from the previous ones (wind and
  attitude bookkeeping, the lat/lon read back from ECEF), so it is reloaded from
  ``assets/jsbsim/recondition_zero.xml``, which sets position, attitude and velocity directly to
  the values ``FGInitialCondition::InitializeIC`` gives a new FDM, after two setters have put its
  latitude/altitude modes back to theirs;
* the centre of gravity: in the first frame of a reset the tank inertias are taken about the CG
  of the frame before (``FGPropulsion::CalculateTankInertias`` runs before ``FGMassBalance::Run``),
  which is (0, 0, 0) in a new FDM. One frame with the tanks empty and the pilot point mass moved
  to cancel the empty-weight moment exactly makes the stored CG exactly 0 again; the tanks are
  refilled by the reset and the point mass is restored;
* the kinematic FCS components: each frame they start from their output property (gear position,
  surfaces, speed brake, hook, canopy), which a reset leaves alone, so those are put back to their
  values as loaded (a used FDM would, for instance, start lowering the gear from "up" in the reset
  frames, where a new one has it down); the two flap kinematics without an output property
  (``fcs/tef-control``, ``fcs/lef-control``) keep their own position, and a trim-mode frame in a
  state whose flap schedules command 0 (``assets/jsbsim/recondition_wash.xml``) puts it back to 0.

Everything else is reset by JSBSim's ``ResetToInitialConditions``. `Reconditioner.run` checks that the CG
and the flaps came out exactly 0; if not, and for other JSBSim versions (`reuse_supported`), the caller
loads a new FDM instead.
"""

from __future__ import annotations

import os
from typing import Optional

from jetx.paths import ASSETS_DIR

# The JSBSim versions whose reset path this was traced in and tested against; with any other version
# every reset loads a new FDM (slower, equally exact).
_REUSE_JSBSIM_VERSIONS = ("1.3.3",)
_ASSETS = str(ASSETS_DIR / "jsbsim")
_RECONDITION_WASH_IC = os.path.join(_ASSETS, "recondition_wash.xml")
_RECONDITION_ZERO_IC = os.path.join(_ASSETS, "recondition_zero.xml")
_REUSE_SUPPORTED: Optional[bool] = None
_EMPTY_WEIGHT_MOMENT: Optional[tuple[float, float, float]] = None


def reuse_supported() -> bool:
    """True if a used FDM may be reconditioned (a tested JSBSim version and the reset files present)."""
    global _REUSE_SUPPORTED
    if _REUSE_SUPPORTED is None:
        import jsbsim

        _REUSE_SUPPORTED = (
            getattr(jsbsim, "__version__", "") in _REUSE_JSBSIM_VERSIONS
            and os.path.isfile(_RECONDITION_WASH_IC)
            and os.path.isfile(_RECONDITION_ZERO_IC)
            and _empty_weight_moment() is not None
        )
    return _REUSE_SUPPORTED


def _empty_weight_moment() -> Optional[tuple[float, float, float]]:
    """EmptyWeight * CG_base (lbs in) of the F-16 as JSBSim computes it, from the model's
    ``<mass_balance>``; None if the file or the units are not the expected ones."""
    global _EMPTY_WEIGHT_MOMENT
    if _EMPTY_WEIGHT_MOMENT is None:
        import xml.etree.ElementTree as ET

        import jsbsim

        path = os.path.join(os.path.dirname(os.path.abspath(jsbsim.__file__)), "aircraft", "f16", "f16.xml")
        try:
            mb = ET.parse(path).getroot().find("mass_balance")
            wt = mb.find("emptywt")
            cg = next(e for e in mb.findall("location") if e.get("name") == "CG")
            if wt.get("unit", "LBS") != "LBS" or cg.get("unit", "IN") != "IN":
                return None
            w = float(wt.text)
            # Element-wise double products, as FGMassBalance::Run forms EmptyWeight*vbaseXYZcg.
            _EMPTY_WEIGHT_MOMENT = tuple(w * float(cg.find(a).text) for a in "xyz")  # type: ignore[assignment]
        except (OSError, ET.ParseError, AttributeError, StopIteration, TypeError, ValueError):
            return None
    return _EMPTY_WEIGHT_MOMENT


def _fcs_kinematics() -> Optional[list[tuple[str, list[str]]]]:
    """(name, output properties) of every kinematic or actuator component of the F-16's flight control
    and systems files; None if they cannot be read."""
    global _KINEMATICS
    if _KINEMATICS is None:
        import glob
        import xml.etree.ElementTree as ET

        import jsbsim

        folder = os.path.join(os.path.dirname(os.path.abspath(jsbsim.__file__)), "aircraft", "f16")
        found = []
        try:
            for path in [os.path.join(folder, "f16.xml"), *sorted(glob.glob(os.path.join(folder, "Systems", "*.xml")))]:
                for tag in ("kinematic", "actuator"):
                    for c in ET.parse(path).getroot().iter(tag):
                        found.append((c.get("name"), [o.text.strip() for o in c.findall("output")]))
        except (OSError, ET.ParseError, AttributeError):
            return None
        _KINEMATICS = found
    return _KINEMATICS


_KINEMATICS: Optional[list[tuple[str, list[str]]]] = None


class Reconditioner:
    """What `run` needs of one FDM: tank and point-mass nodes, the point masses as loaded, the CG nodes,
    the kinematic FCS components' values as loaded and the empty-weight moment to cancel."""

    def __init__(self, tanks: list, masses: list, cg: list, held: list, free: list,
                 cancel: tuple[float, float, float]) -> None:
        self._tank_nodes, self._point_masses, self._cg_nodes = tanks, masses, cg
        self._held_outputs, self._free_kinematics = held, free
        self._cancel_moment = cancel

    @classmethod
    def prepare(cls, pm) -> Optional["Reconditioner"]:  # noqa: ANN001 - jsbsim's property manager
        """Read what `run` needs from a freshly loaded FDM's property manager; None (never re-use this
        FDM) if the model does not have what it needs."""
        cancel = _empty_weight_moment()
        if cancel is None:
            return None
        tanks, masses = [], []
        while (n := pm.get_node(f"propulsion/tank[{len(tanks)}]/contents-lbs", False)) is not None:
            tanks.append(n)
        while (w := pm.get_node(f"inertia/pointmass-weight-lbs[{len(masses)}]", False)) is not None:
            xyz = [pm.get_node(f"inertia/pointmass-location-{a}-inches[{len(masses)}]", False) for a in "XYZ"]
            if any(n is None for n in xyz):
                return None
            masses.append((w, *xyz, w.get_double_value(), *(n.get_double_value() for n in xyz)))
        cg = [pm.get_node(f"inertia/cg-{a}-in", False) for a in "xyz"]
        kinematics = _fcs_kinematics()
        if not masses or any(n is None for n in cg) or kinematics is None:
            return None
        # Kinematic FCS components start each frame from their output property (if they have one) or
        # from their own value: both survive a reset, so their values as loaded are kept to restore.
        held, free = [], []
        for name, outputs in kinematics:
            for prop in outputs or [name]:
                n = pm.get_node(prop.lstrip("/"), False)
                if n is None:
                    return None
                (held if outputs else free).append((n, n.get_double_value()))
        return cls(tanks, masses, cg, held, free, cancel)

    def run(self, fdm) -> bool:  # noqa: ANN001 - jsbsim.FGFDMExec
        """Put the used `fdm` (the one `prepare` read) back into the state a freshly loaded one starts a
        flight from (module docstring); True when it did, False when a new FDM has to be loaded instead."""
        ic = fdm.get_ic()
        # Centre of gravity exactly 0: tanks empty, the first point mass of weight 1 at minus the
        # empty-weight moment (so EmptyWeight * CG_base + 1 * location = 0 exactly), the others weightless.
        for n in self._tank_nodes:
            n.set_double_value(0.0)
        for k, (w, x, y, z, *_) in enumerate(self._point_masses):
            w.set_double_value(1.0 if k == 0 else 0.0)
            if k == 0:
                for n, m in zip((x, y, z), self._cancel_moment):
                    n.set_double_value(-m)
        ok = ic.load(_RECONDITION_WASH_IC, False)
        if ok:
            # One trim-mode reset-less initialisation (2 frames, integration suspended): the mass model
            # runs with the CG-cancelling masses and the flap kinematics jump to their (zero) commands.
            fdm.set_trim_status(True)
            fdm.run_ic()
            fdm.set_trim_status(False)
            ok = all(n.get_double_value() == 0.0 for n in self._cg_nodes) and all(
                n.get_double_value() == v for n, v in self._free_kinematics
            )
        for n, v in self._held_outputs:  # gear, surfaces, speed brake, hook, canopy as loaded
            n.set_double_value(v)
        for w, x, y, z, w0, x0, y0, z0 in self._point_masses:
            w.set_double_value(w0)
            x.set_double_value(x0)
            y.set_double_value(y0)
            z.set_double_value(z0)
        if not ok:
            return False
        # The initial-condition object as InitializeIC leaves it: latitude mode geocentric and altitude
        # mode above sea level (these two setters), then position, attitude and velocity set directly.
        fdm["ic/lat-gc-rad"] = 0.0
        fdm["ic/h-sl-ft"] = 0.0
        return bool(ic.load(_RECONDITION_ZERO_IC, False))
