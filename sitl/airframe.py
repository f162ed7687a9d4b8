"""Airframe files: a JSBSim aircraft definition plus the rotor table it includes.

An airframe is a folder `airframes/<name>/` holding `<name>.xml` (JSBSim: mass, inertia,
legs, drag, one external force per rotor with its magnitude F = k*rpm^2, k = MassLift*g/RPMLift^2,
and the rotors' reaction torque), `rotors.xml` (the rotor table: a JSBSim system that declares
each rotor's parameters and integrates its motor lag to the rpm) and, optionally,
`autopilot.toml`: the autopilot's parameters for this frame, as a PX4 airframe file sets them
(`[params]`, e.g. MPC_THR_HOVER and the rate gains). This module reads them into SI, body-FRD
dataclasses.

What the autopilot knows of the frame is only parameters (`autopilot_defaults`): the rotor
layout measured from the frame (CA_ROTOR*, the thrust curve THR_MDL_FAC = 1 of F ~ rpm^2), then
the file's values. Mass and inertia stay the simulator's.
"""

from __future__ import annotations

import math
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from mavfleet.autopilot.mathutil import GRAVITY
from mavfleet.sitl.units import FT_TO_M, N_TO_LBF, NM_TO_LBF_FT

_LENGTH_TO_M = {"M": 1.0, "FT": FT_TO_M, "IN": 0.0254}
_MASS_TO_KG = {"KG": 1.0, "LBS": 0.45359237}
_INERTIA_TO_KG_M2 = {"KG*M2": 1.0, "SLUG*FT2": 1.35581795}
_ROTOR_KEYS = ("mass-lift-kg", "rpm-lift", "rpm-max", "spin", "tau-s", "torque-lift-nm", "diameter-m")


class AirframeError(ValueError):
    """An airframe file is missing or malformed; the message names the file and the element."""


@dataclass(frozen=True, slots=True)
class RotorSpec:
    """One rotor: position in body FRD (m) and its motor/propeller model.

    Thrust acts along -z body: F = k * rpm^2 with k = mass_lift_kg * g / rpm_lift^2 (N/rpm^2).
    Reaction torque about +z body: -spin * k_m * rpm^2 with k_m = torque_lift_nm / rpm_lift^2.
    spin is +1 for clockwise seen from above, -1 for counter-clockwise.
    """

    name: str
    position_m: tuple[float, float, float]
    mass_lift_kg: float
    rpm_lift: float
    rpm_max: float
    spin: int
    tau_s: float
    torque_lift_nm: float
    diameter_m: float

    @property
    def k_n_per_rpm2(self) -> float:
        return self.mass_lift_kg * GRAVITY / self.rpm_lift**2

    @property
    def km_nm_per_rpm2(self) -> float:
        return self.torque_lift_nm / self.rpm_lift**2

    @property
    def max_thrust_n(self) -> float:
        return self.k_n_per_rpm2 * self.rpm_max**2

    @property
    def torque_per_thrust_m(self) -> float:
        return self.km_nm_per_rpm2 / self.k_n_per_rpm2


@dataclass(frozen=True, slots=True)
class BatterySpec:
    """Flight battery: LiPo cells in series and capacity (mAh)."""

    cells: int
    capacity_mah: float


@dataclass(frozen=True, slots=True)
class Airframe:
    """Physical description of one quadrotor, SI units, body FRD."""

    name: str
    folder: Path
    mass_kg: float
    inertia_kg_m2: tuple[float, float, float]
    rotors: tuple[RotorSpec, ...]
    gear_depth_m: float  # distance from the CG down to the lowest contact point
    battery: BatterySpec
    autopilot_params: dict[str, float]  # autopilot.toml's [params]

    @property
    def collision_radii_m(self) -> tuple[float, float, float]:
        """The vehicle's collision shape (mavfleet.sitl.world): an ellipsoid about the CG, body FRD semi-axes
        through the rotor tips (the farthest hub plus half a propeller) and down to the feet (gear_depth_m).
        quad_x: 0.345, 0.345, 0.10 m; quad_250: 0.189, 0.189, 0.05 m."""
        reach = max(math.hypot(r.position_m[0], r.position_m[1]) + r.diameter_m / 2 for r in self.rotors)
        return (reach, reach, self.gear_depth_m)

    @property
    def max_thrust_n(self) -> float:
        return sum(r.max_thrust_n for r in self.rotors)

    @property
    def hover_command(self) -> float:
        """Normalised rotor command that hovers with all rotors equal (thrust ~ cmd^2)."""
        return math.sqrt(self.mass_kg * GRAVITY / self.max_thrust_n)


def airframes_root() -> Path:
    """Folder holding the airframes shipped with mavfleet."""
    return Path(str(resources.files("mavfleet.sitl") / "airframes"))


def available_airframes() -> list[str]:
    root = airframes_root()
    return sorted(p.name for p in root.iterdir() if (p / f"{p.name}.xml").is_file())


def load_airframe(name_or_folder: str | Path) -> Airframe:
    """Load a shipped airframe by name (e.g. "quad_x") or any airframe folder by path."""
    folder = Path(name_or_folder)
    if not folder.is_dir():
        shipped = airframes_root() / str(name_or_folder)
        if not shipped.is_dir():
            raise AirframeError(
                f"airframe {str(name_or_folder)!r} not found: not a folder, and not one of "
                f"the shipped airframes {available_airframes()}"
            )
        folder = shipped
    main_file = folder / f"{folder.name}.xml"
    main = _parse(main_file)
    rotor_file = folder / "rotors.xml"
    rotor_root = _parse(rotor_file)
    rotor_props = _rotor_properties(rotor_root, rotor_file)
    _check_motor_lags(rotor_root, rotor_file, rotor_props)
    battery = _battery(rotor_root, rotor_file)

    mass_el = _child(main, "mass_balance", main_file)
    mass = _number(_child(mass_el, "emptywt", main_file), main_file, _MASS_TO_KG, "LBS")
    inertia = tuple(
        _number(_child(mass_el, axis, main_file), main_file, _INERTIA_TO_KG_M2, "SLUG*FT2")
        for axis in ("ixx", "iyy", "izz")
    )
    rotors = []
    reactions = _child(main, "external_reactions", main_file)
    for force in reactions.findall("force"):
        name = force.get("name", "")
        if not name.startswith("rotor-"):
            continue
        props = rotor_props.get(name)
        if props is None:
            raise AirframeError(f"{rotor_file}: no <property> entries for {name} (rotors/{name}/...)")
        rotors.append(
            RotorSpec(
                name=name,
                position_m=_location_frd(force, main_file),
                mass_lift_kg=props["mass-lift-kg"],
                rpm_lift=props["rpm-lift"],
                rpm_max=props["rpm-max"],
                spin=int(props["spin"]),
                tau_s=props["tau-s"],
                torque_lift_nm=props["torque-lift-nm"],
                diameter_m=props["diameter-m"],
            )
        )
    if len(rotors) != 4:
        raise AirframeError(
            f"{main_file}: <external_reactions> must define 4 <force name='rotor-N'>, found {len(rotors)}"
        )
    _check_rotor_coefficients(reactions, main_file, {r.name: r for r in rotors}, rotor_file)
    _check_external_reactions(reactions, main_file)
    contacts = _child(main, "ground_reactions", main_file).findall("contact")
    if len(contacts) < 3:
        raise AirframeError(f"{main_file}: <ground_reactions> needs at least 3 <contact>, found {len(contacts)}")
    gear_depth = max(_location_frd(c, main_file)[2] for c in contacts)
    return Airframe(
        name=folder.name,
        folder=folder,
        mass_kg=mass,
        inertia_kg_m2=inertia,  # type: ignore[arg-type]
        rotors=tuple(rotors),
        gear_depth_m=gear_depth,
        battery=battery,
        autopilot_params=_autopilot_params(folder / "autopilot.toml"),
    )


def autopilot_defaults(airframe: Airframe | str | Path) -> dict[str, float]:
    """The autopilot's parameters for this frame (an Airframe, or a shipped name or folder): rotor layout
    (CA_ROTOR*, measured from the JSBSim geometry to the millimetre), thrust curve, battery pack (BAT1_N_CELLS,
    BAT1_CAPACITY, as a PX4 airframe file sets them), then the airframe's autopilot.toml."""
    if not isinstance(airframe, Airframe):
        airframe = load_airframe(airframe)
    out: dict[str, float] = {"CA_ROTOR_COUNT": len(airframe.rotors), "THR_MDL_FAC": 1.0}
    out.update(BAT1_N_CELLS=airframe.battery.cells, BAT1_CAPACITY=airframe.battery.capacity_mah)
    for i, r in enumerate(airframe.rotors):
        out[f"CA_ROTOR{i}_PX"] = round(r.position_m[0], 3)
        out[f"CA_ROTOR{i}_PY"] = round(r.position_m[1], 3)
        out[f"CA_ROTOR{i}_CT"] = round(r.max_thrust_n, 2)
        out[f"CA_ROTOR{i}_KM"] = round(-r.spin * r.torque_per_thrust_m, 4)  # PX4: + counter-clockwise
    out.update(airframe.autopilot_params)
    return out


def _autopilot_params(path: Path) -> dict[str, float]:
    if not path.is_file():
        return {}
    from mavfleet.autopilot.params import ParameterError, ParameterStore

    try:
        doc = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise AirframeError(f"{path}: malformed TOML: {exc}") from None
    unknown = sorted(set(doc) - {"params"})
    if unknown:
        raise AirframeError(f"{path}: unknown table or key {unknown[0]!r} (expected [params])")
    params = doc.get("params", {})
    if not isinstance(params, dict):
        raise AirframeError(f"{path}: params must be a table")
    store = ParameterStore()
    for name, value in params.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise AirframeError(f"{path}: params.{name} = {value!r} is not a number")
        try:
            store.set(name, value)
        except ParameterError as exc:
            raise AirframeError(f"{path}: params.{name}: {exc}") from None
    return {name: float(value) for name, value in params.items()}


def _parse(path: Path) -> ET.Element:
    if not path.is_file():
        raise AirframeError(f"{path}: file not found")
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise AirframeError(f"{path}: malformed XML: {exc}") from None


def _child(parent: ET.Element, tag: str, path: Path) -> ET.Element:
    el = parent.find(tag)
    if el is None:
        raise AirframeError(f"{path}: <{parent.tag}> has no <{tag}> element")
    return el


def _number(el: ET.Element, path: Path, units: dict[str, float], default_unit: str) -> float:
    unit = el.get("unit", default_unit)
    if unit not in units:
        raise AirframeError(f"{path}: <{el.tag}> has unit {unit!r}, expected one of {sorted(units)}")
    try:
        value = float((el.text or "").strip())
    except ValueError:
        raise AirframeError(f"{path}: <{el.tag}> must be a number, got {el.text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise AirframeError(f"{path}: <{el.tag}> must be a positive number, got {value!r}")
    return value * units[unit]


def _location_frd(el: ET.Element, path: Path) -> tuple[float, float, float]:
    """A JSBSim <location> (structural frame: x aft, y right, z up) as body FRD metres."""
    loc = _child(el, "location", path)
    unit = loc.get("unit", "IN")
    if unit not in _LENGTH_TO_M:
        raise AirframeError(f"{path}: <location> of {el.get('name')!r} has unit {unit!r}")
    xyz = []
    for axis in ("x", "y", "z"):
        try:
            xyz.append(float((_child(loc, axis, path).text or "").strip()) * _LENGTH_TO_M[unit])
        except ValueError:
            raise AirframeError(f"{path}: <location><{axis}> of {el.get('name')!r} is not a number") from None
    return (-xyz[0], xyz[1], -xyz[2])


def _rotor_properties(root: ET.Element, path: Path) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for prop in root.findall("property"):  # declarations; references sit inside functions
        parts = (prop.text or "").strip().split("/")
        if len(parts) != 3 or parts[0] != "rotors" or parts[2] not in _ROTOR_KEYS:
            continue
        try:
            value = float(prop.get("value", ""))
        except ValueError:
            raise AirframeError(f"{path}: <property>{prop.text}</property> needs a numeric value attribute") from None
        out.setdefault(parts[1], {})[parts[2]] = value
    for rotor, values in out.items():
        missing = [k for k in _ROTOR_KEYS if k not in values]
        if missing:
            raise AirframeError(f"{path}: rotor {rotor} lacks <property> rotors/{rotor}/{missing[0]}")
        for key in ("mass-lift-kg", "rpm-lift", "rpm-max", "tau-s", "diameter-m"):
            if not math.isfinite(values[key]) or values[key] <= 0:
                raise AirframeError(f"{path}: rotors/{rotor}/{key} must be positive, got {values[key]!r}")
        if values["spin"] not in (1.0, -1.0):
            raise AirframeError(f"{path}: rotors/{rotor}/spin must be 1 or -1, got {values['spin']!r}")
    return out


def _check_motor_lags(root: ET.Element, path: Path, rotor_props: dict[str, dict[str, float]]) -> None:
    """A rotor's lag filter (rotors/rotor-N/rpm) given its c1 as a number must have it 1 / tau-s, the motor time
    constant the table gives the autopilot. (A c1 given as a property is JSBSim's to compute.)"""
    for lag in root.iter("lag_filter"):
        parts = lag.get("name", "").split("/")
        c1 = lag.find("c1")
        if len(parts) != 3 or parts[0] != "rotors" or parts[2] != "rpm" or c1 is None:
            continue
        text = (c1.text or "").strip()
        try:
            value = float(text)
        except ValueError:
            continue  # a property
        tau = rotor_props.get(parts[1], {}).get("tau-s")
        if tau is not None and not math.isclose(value, 1.0 / tau, rel_tol=1e-12):
            raise AirframeError(f"{path}: the lag filter {lag.get('name')} has c1 {text}, which must be 1 / tau-s = "
                                f"{1.0 / tau!r} (rotors/{parts[1]}/tau-s is {tau!r})")  # fmt: skip


# what mavfleet.sitl.quadrotor writes, besides the rotors: the disturbance force (local NED) and the contact moment
_WRITTEN_REACTIONS = (("force", "disturbance", "LOCAL"), ("moment", "contact", "BODY"))


def _check_external_reactions(reactions: ET.Element, path: Path) -> None:
    """The external reactions the simulation writes are there, in their frames."""
    for tag, name, frame in _WRITTEN_REACTIONS:
        found = [el for el in reactions.findall(tag) if el.get("name") == name]
        if len(found) != 1 or found[0].get("frame") != frame:
            raise AirframeError(
                f"{path}: <external_reactions> needs one <{tag} name='{name}' frame='{frame}'> (mavfleet.sitl writes "
                f"it as its direction vector at a magnitude of 1; see the shipped quad_x.xml)"
            )


def _check_rotor_coefficients(reactions: ET.Element, path: Path, rotors: dict[str, RotorSpec], table: Path) -> None:
    """A rotor's thrust (its force's function) or reaction torque (a term of the rotors-yaw moment) written as a
    number times the rotor's rpm times its rpm must have the number the rotor table gives: k * N_TO_LBF
    (lbf/rpm^2) for the thrust, -spin * k_m * NM_TO_LBF_FT (lbf ft/rpm^2) for the torque, as the autopilot's
    CA_ROTOR* are computed from the table. (A function of another form is JSBSim's to compute.)"""
    terms = [
        (f.get("name"), "thrust (lbf)", p) for f in reactions.findall("force") for p in f.iterfind("function/product")
    ]
    terms += [(None, "reaction torque (lbf ft)", p) for m in reactions.findall("moment")
              for p in m.iterfind("function/sum/product")]  # fmt: skip
    for owner, what, product in terms:
        found = _rpm2_term(product)
        if found is None or found[0] not in rotors or owner not in (None, found[0]):
            continue
        rotor, text = rotors[found[0]], found[1]
        expected = rotor.k_n_per_rpm2 * N_TO_LBF if owner else -rotor.spin * rotor.km_nm_per_rpm2 * NM_TO_LBF_FT
        try:
            value = float(text)
        except ValueError:
            raise AirframeError(f"{path}: the {what} of {rotor.name} has a <value> {text!r}, not a number") from None
        if not math.isclose(value, expected, rel_tol=1e-9):
            raise AirframeError(f"{path}: the {what} of {rotor.name} is {text} * rpm^2, which must be {expected!r} * "
                                f"rpm^2 from the rotor table {table.name} (mass-lift-kg, rpm-lift, torque-lift-nm, "
                                "spin)")  # fmt: skip


def _rpm2_term(product: ET.Element) -> tuple[str, str] | None:
    """(rotor name, the number's text) of a <product> of one <value> and one rotor's rpm twice; None otherwise."""
    values = product.findall("value")
    names = {(p.text or "").strip() for p in product.findall("property")}
    if len(product) != 3 or len(values) != 1 or len(names) != 1:
        return None
    parts = names.pop().split("/")
    if len(parts) != 3 or parts[0] != "rotors" or parts[2] != "rpm":
        return None
    return parts[1], (values[0].text or "").strip()


def _battery(root: ET.Element, path: Path) -> BatterySpec:
    values = {}
    for prop in root.findall("property"):
        name = (prop.text or "").strip()
        if name in ("battery/cells", "battery/capacity-mah"):
            try:
                values[name] = float(prop.get("value", ""))
            except ValueError:
                raise AirframeError(f"{path}: <property>{name}</property> needs a numeric value attribute") from None
    for name in ("battery/cells", "battery/capacity-mah"):
        if name not in values:
            raise AirframeError(f"{path}: no <property> {name}")
    cells, capacity = values["battery/cells"], values["battery/capacity-mah"]
    if cells != int(cells) or not 1 <= cells <= 14:
        raise AirframeError(f"{path}: battery/cells must be a whole number in [1, 14], got {cells!r}")
    if not (math.isfinite(capacity) and capacity > 0):
        raise AirframeError(f"{path}: battery/capacity-mah must be positive, got {capacity!r}")
    return BatterySpec(int(cells), capacity)
