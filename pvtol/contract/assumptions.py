"""Read and check the model assumptions and the design file (no sympy here).

`derive/assumptions.toml` has exactly two tables: ``[fixed]`` (numbers
substituted before the derivation) and ``[parameters]`` (symbols that stay
symbolic and become the runtime input ``p`` of every generated function).
Every model symbol stands in exactly one of them.

The runtime imports this module too, to check that ``generated/`` was
written from the assumptions file that is on disk now.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

from .errors import InputError

#: The contract (this folder) and the symbolic stage: derive/ beside pvtol/ in a checkout, pvtol/derive in the
#: wheel (pyproject.toml maps it). Found by path, not imported: the runtime imports nothing of the symbolic stage.
CONTRACT_DIR = Path(__file__).resolve().parent
_PACKAGED = CONTRACT_DIR.parent / "derive"
DERIVE_DIR = _PACKAGED if _PACKAGED.is_dir() else CONTRACT_DIR.parent.parent / "derive"
DEFAULT_ASSUMPTIONS = DERIVE_DIR / "assumptions.toml"
DEFAULT_DESIGN = DERIVE_DIR / "design.toml"

#: What the generator reads besides the two TOML files, so what ``source_hash`` covers: the symbolic stage's
#: Python and C templates in every subfolder, and the contract's Python (RK4 chunking, emitted symbol names, these
#: rules), which the generator writes into generated/ too.
SOURCE_SUFFIXES = (".py", ".c", ".h")

#: Every symbol of the model, in the order of the parameter vector ``p``,
#: with what a physical value must satisfy.
MODEL_SYMBOLS = {
    "m_v": ("mass of the vehicle (kg)", "> 0"),
    "m_p": ("mass of the pendulum (kg)", "> 0"),
    "l_p": ("distance from the vehicle's centre of mass to the pendulum's (m)", "> 0"),
    "g": ("gravitational acceleration (m/s^2)", "> 0"),
    "i_v": ("moment of inertia of the vehicle (kg m^2)", "> 0"),
    "i_p": ("moment of inertia of the pendulum about its centre of mass (kg m^2)", ">= 0"),
}
TABLES = ("fixed", "parameters")
#: The rotors' geometry ([rotors] of the assumptions file): what each entry is and what it must satisfy. The
#: paper's u_2 = f_2 - f_1 is a vehicle whose rotors sit moment_arm = 1 m from its centre of mass.
ROTORS = {"moment_arm": ("distance of each rotor from the vehicle's centre of mass, u_2 = a (f_2 - f_1) (m)", "> 0")}


class AssumptionsError(InputError):
    """An assumptions or design file that cannot be used, with the reason."""


@dataclass(frozen=True)
class Assumptions:
    """The checked content of an assumptions file.

    Attributes
    ----------
    fixed : dict of str to Fraction
        Symbols replaced by exact numbers before the derivation.
    parameters : dict of str to float
        Symbols kept symbolic, in the order of ``p``, with their defaults.
    path : Path
        Where the file was read from.
    rotors : dict of str to float
        The rotors' geometry (ROTORS): the moment arm a of u_2 = a (f_2 - f_1).
    """

    fixed: dict
    parameters: dict
    path: Path
    rotors: dict = field(default_factory=dict)

    @property
    def parameter_names(self) -> list[str]:
        return list(self.parameters)

    def normalised(self) -> dict:
        """The content as plain data in a canonical form (the hashed form)."""
        return {
            "fixed": {k: _canon(float(v)) for k, v in sorted(self.fixed.items())},
            "parameters": {k: _canon(v) for k, v in self.parameters.items()},
            "rotors": {k: _canon(v) for k, v in sorted(self.rotors.items())},
        }

    @property
    def hash(self) -> str:
        return sha256_of(self.normalised())


def _canon(value: float) -> str:
    return repr(float(value))


def sha256_of(data) -> str:
    """SHA-256 of ``data`` written as canonical JSON."""
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def manifest_sha256(manifest: dict) -> str:
    """SHA-256 of a manifest's content without its own ``manifest_sha256`` entry."""
    return sha256_of({k: v for k, v in manifest.items() if k != "manifest_sha256"})


def source_files(derive_dir=None) -> list[tuple[str, Path]]:
    """The generator's sources, as (name, path) in name order: derive/** and pvtol/contract/*.

    Names are ``derive/<path>`` and ``contract/<path>`` (POSIX, relative), whatever the folders are called
    on disk, so that a checkout and a wheel hash alike; ``__pycache__`` and other suffixes are left out.
    """
    out = []
    for label, root in (("derive", Path(derive_dir) if derive_dir else DERIVE_DIR), ("contract", CONTRACT_DIR)):
        if not root.is_dir():
            continue
        for path in root.rglob("*"):
            rel = path.relative_to(root)
            if path.suffix in SOURCE_SUFFIXES and "__pycache__" not in rel.parts and path.is_file():
                out.append((f"{label}/{rel.as_posix()}", path))
    return sorted(out)


def source_hash(derive_dir=None) -> str | None:
    """SHA-256 over ``source_files()`` (names and contents); None where the symbolic stage is not on disk."""
    files = source_files(derive_dir)
    if not any(name.startswith("derive/") for name, _ in files):
        return None
    h = hashlib.sha256()
    for name, path in files:
        h.update(name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def _read_toml(path: Path) -> dict:
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise AssumptionsError(f"{path}: file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise AssumptionsError(f"{path}: not valid TOML: {exc}") from None


def _number(path, where, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise AssumptionsError(f"{path}: {where} = {value!r} is not a number; allowed: a finite int or float")
    if not math.isfinite(value):
        raise AssumptionsError(f"{path}: {where} = {value!r} is not finite; allowed: a finite number")
    return float(value)


def _check_tables(path, data, allowed):
    for table in data:
        if table not in allowed:
            raise AssumptionsError(
                f"{path}: unknown table [{table}]; allowed tables: " + ", ".join(f"[{t}]" for t in allowed)
            )
        if not isinstance(data[table], dict):
            raise AssumptionsError(f"{path}: {table} must be a table ([{table}])")


def physical_error(key: str, value: float) -> str | None:
    """Why ``value`` is not a physical value of model symbol ``key`` (None if it is)."""
    meaning, rule = MODEL_SYMBOLS[key]
    ok = value > 0 if rule == "> 0" else value >= 0
    return None if ok else f"{key} = {value!r} is not physical: {key} is the {meaning} and must be {rule}"


def _physical(path, table, key, value):
    why = physical_error(key, value)
    if why:
        raise AssumptionsError(f"{path}: [{table}] {why}")


def load_assumptions(path=DEFAULT_ASSUMPTIONS) -> Assumptions:
    """Read and check an assumptions file.

    Parameters
    ----------
    path : path-like
        The TOML file, by default ``derive/assumptions.toml``.

    Returns
    -------
    Assumptions

    Raises
    ------
    AssumptionsError
        For an unknown table or key, a key missing from both tables or in
        both, a value that is not a finite number, or a non-physical value;
        the message names the key, the value and what is allowed.
    """
    path = Path(path)
    data = _read_toml(path)
    _check_tables(path, data, TABLES + ("rotors",))
    rotors = data.get("rotors")
    if rotors is None:
        raise AssumptionsError(
            f"{path}: table [rotors] is missing (moment_arm = the rotors' distance from the centre (m))"
        )
    for key in rotors:
        if key not in ROTORS:
            raise AssumptionsError(f"{path}: unknown key {key!r} in [rotors]; allowed keys: " + ", ".join(ROTORS))
    geometry = {}
    for key, (meaning, rule) in ROTORS.items():
        if key not in rotors:
            raise AssumptionsError(f"{path}: key {key!r} missing from [rotors] ({meaning})")
        value = _number(path, f"[rotors] {key}", rotors[key])
        if not value > 0:
            raise AssumptionsError(f"{path}: [rotors] {key} = {value!r} is not physical: the {meaning} must be {rule}")
        geometry[key] = value
    seen: dict[str, str] = {}
    values: dict[str, dict[str, float]] = {t: {} for t in TABLES}
    for table in TABLES:
        for key, raw in data.get(table, {}).items():
            if key not in MODEL_SYMBOLS:
                raise AssumptionsError(
                    f"{path}: unknown key {key!r} in [{table}]; allowed keys: " + ", ".join(MODEL_SYMBOLS)
                )
            if key in seen:
                raise AssumptionsError(
                    f"{path}: key {key!r} is in both [fixed] and [parameters]; "
                    "each model symbol must be in exactly one table"
                )
            seen[key] = table
            value = _number(path, f"[{table}] {key}", raw)
            _physical(path, table, key, value)
            values[table][key] = value
    missing = [k for k in MODEL_SYMBOLS if k not in seen]
    if missing:
        raise AssumptionsError(
            f"{path}: key(s) {', '.join(missing)} missing from both [fixed] and "
            "[parameters]; each model symbol must be in exactly one table"
        )
    fixed = {k: Fraction(repr(v)) for k, v in values["fixed"].items()}
    # the order of p is the order of MODEL_SYMBOLS, whatever the file's order
    params = {k: values["parameters"][k] for k in MODEL_SYMBOLS if k in values["parameters"]}
    return Assumptions(fixed=fixed, parameters=params, path=path, rotors=geometry)


#: What a value of each kind of DESIGN_SCHEMA must satisfy. The generated
#: manifest carries the rule of every gain entry (pvtol checks gain overrides
#: with ``rule_error``); "<= NAME" compares with another entry.
RULES = {"+": "> 0", "(0,1)": "in (0, 1)", "any": "finite", ">=0": ">= 0"}

#: How the observers of a sampled controller advance over a period (pvtol/core/implementation.py)
DISCRETIZATIONS = ("forward-euler", "zoh")
#: What the observers take as the input the plant receives: the command (the paper) or the controller's
#: model of the input its actuators deliver
OBSERVER_INPUTS = ("commanded", "applied")
#: Where the observers start: at zero (the paper) or, for the states that estimate a measured output, there
OBSERVER_STARTS = ("zero", "measured")
#: The discrete observers' form: u_k from the prediction xo_k (the paper's loop sampled) or from xo_k
#: corrected with the sample's measurement (the current estimator)
ESTIMATORS = ("predictive", "current")
#: What drives the vehicle (pvtol/core/implementation.py): the paper's two inputs as a box of limits, or two rotors
#: f_1, f_2 in [0, f_max], u_1 = f_1 + f_2, u_2 = a (f_2 - f_1) ([rotors] moment_arm of the assumptions)
ACTUATORS = ("box", "rotors")
#: How a command the rotors cannot give is given up (pvtol/contract/sampled.py ``mix``): "attitude" keeps u_2 and
#: gives up u_1 (flight stacks' attitude priority), "thrust" keeps u_1 and gives up u_2, "clip" clips each rotor
MIXERS = ("attitude", "thrust", "clip")
#: the design keys that take one of a list of names
CHOICES = {
    "actuators": ACTUATORS,
    "mixer": MIXERS,
    "discretization": DISCRETIZATIONS,
    "observer_input": OBSERVER_INPUTS,
    "observer_start": OBSERVER_STARTS,
    "estimator": ESTIMATORS,
}


def rule_error(where: str, value: float, rule: str, others=None) -> str | None:
    """Why ``value`` breaks ``rule`` (one of RULES' values, or "<= NAME" with NAME in ``others``); None if it does
    not."""
    if not math.isfinite(value):
        return f"{where} = {value!r} is not finite"
    if rule == "> 0":
        ok = value > 0
    elif rule == "in (0, 1)":
        ok = 0 < value < 1
    elif rule == "finite":
        ok = True
    elif rule == ">= 0":
        ok = value >= 0
    elif rule.startswith("<= "):
        other = rule[3:]
        ok = value <= others[other]
        rule = f"<= {other} = {others[other]!r}"
    else:
        raise InputError(f"unknown rule {rule!r}")
    return None if ok else f"{where} = {value!r}; allowed: a number {rule}"


#: The layout of design.toml: table -> key -> kind ("+", "(0,1)", "any" (see RULES), "vector:N").
#: A key that is an entry of a controller's gain vector ``k`` is spelt as that gain's name
#: (the manifest's ``gain_names``: k_alpha_1, omega_n_y, K_3, A_ref, ...); the tables group them.
DESIGN_SCHEMA = {
    "alpha_loop": {"k_alpha_1": "+", "k_alpha_2": "+", "omega_n_alpha": "+", "epsilon_alpha": "+"},
    "height_loop": {"k_y_1": "+", "k_y_2": "+", "omega_n_y": "+", "epsilon_y": "+"},
    "flat_loop": {
        "K_1": "any",
        "K_2": "any",
        "K_3": "any",
        "K_4": "any",
        "omega_n_F1": "+",
        "epsilon_F1": "+",
        "omega_n_F3": "+",
        "epsilon_F3": "+",
    },
    "sliding_mode": {
        "v_1": "+",
        "v_2": "+",
        "Q_weight": "+",
        "R_weight": "+",
        "K_L1_printed": "vector:2",
        "K_L2_printed": "vector:6",
    },
    "thrust": {"r1_min_fraction": "(0,1)"},
    "reference": {"sigma_1": "+", "c_1": "any", "sigma_2": "+", "c_2": "any", "A_ref": "any"},
    "wind": {"scale": "vector:3", "period": "+"},
    "tuning": {
        "w_int_alpha_sq": "+",
        "w_ise_ey": "+",
        "w_int_u1_sq": "+",
        "w_int_u2_sq": "+",
        "seeds": "+",
        "seed": "any",
        "sigma": "+",
        "gain_min": "+",
        "gain_max": "+",
        "bandwidth_min": "+",
        "bandwidth_max": "+",
        "damping_min": "+",
        "damping_max": "+",
        "rk4_bound": "+",
        "softmax_beta": "+",
    },
    "implementation": {
        "sample_period": ">=0",
        "discretization": "choice",
        "delay": ">=0",
        "actuator_lag": "vector>=0:2",
        "u1_min": "limit",
        "u1_max": "limit",
        "u2_max": "limit",
        "rate_max": "vector-limit:2",
        "noise_std": "vector>=0:4",
        "quantization": "vector>=0:4",
        "observer_input": "choice",
        "observer_start": "choice",
        "estimator": "choice",
        "controller_actuator_lag": "vector>=0:2",
        "actuators": "choice",
        "mixer": "choice",
        "f_max": "limit",
    },
    "simulation": {
        "dt": "+",
        "horizon": "+",
        "theta0": "any",
        "settle_band": "+",
        "position_bound": "+",
        "rate_bound": "+",
    },
}


#: Keys of design.toml and of gains files before they were spelt as the gains' names:
#: (table, old key) -> the key that replaced it (refused by name, see ``renamed_key_error``).
RENAMED_KEYS = {
    **{
        ("alpha_loop", old): new
        for old, new in (
            ("k_1", "k_alpha_1"),
            ("k_2", "k_alpha_2"),
            ("omega_n", "omega_n_alpha"),
            ("epsilon", "epsilon_alpha"),
        )
    },
    **{
        ("height_loop", old): new
        for old, new in (("k_1", "k_y_1"), ("k_2", "k_y_2"), ("omega_n", "omega_n_y"), ("epsilon", "epsilon_y"))
    },
    ("flat_loop", "K"): "K_1, K_2, K_3, K_4 (one key each)",
    ("reference", "amplitude"): "A_ref",
}


def renamed_key_error(table: str, key: str) -> str | None:
    """Why ``key`` of ``[table]`` is refused when it is an old spelling of a gain's key (None otherwise)."""
    new = RENAMED_KEYS.get((table, key))
    if new is None:
        return None
    return (
        f"key {key!r} in [{table}] is the old spelling: it is now {new}, the gain's name in the manifest's "
        f"gain_names (allowed keys: {', '.join(DESIGN_SCHEMA[table])})"
    )


def wind_hold(dt: float, period: float) -> int:
    """RK4 steps per wind sample: the wind is a zero-order hold at ``period``, which dt must divide.

    Raises
    ------
    ValueError
        If ``period`` is not a whole multiple of ``dt`` (to 1e-9 relative).
    """
    why = hold_error(dt, period)
    if why:
        raise InputError(why)
    return round(period / dt)


def hold_error(dt: float, period: float) -> str:
    """Why the wind period cannot be held over whole steps of ``dt`` ('' if it can)."""
    m = round(period / dt) if dt > 0 else 0
    if m < 1 or abs(m * dt - period) > 1e-9 * period:
        return (
            f"dt = {dt!r} must divide the wind period {period!r} s (the wind is a zero-order hold "
            f"at that period, [wind] period in design.toml); allowed: dt = period / n, n = 1, 2, ..."
        )
    return ""


def _limit(path, where: str, raw) -> float:
    """A limit of design.toml: a number, inf or -inf (no limit), not NaN."""
    if isinstance(raw, bool) or not isinstance(raw, (int, float)) or raw != raw:
        raise AssumptionsError(f"{path}: {where} = {raw!r}; allowed: a number, inf or -inf (no limit)")
    return float(raw)


def load_design(path=DEFAULT_DESIGN) -> dict:
    """Read and check the design file (gains, reference, wind, simulation).

    Returns
    -------
    dict
        ``{table: {key: float or list of float}}`` in the schema's order.

    Raises
    ------
    AssumptionsError
        For an unknown or missing table or key, or a value of the wrong kind.
    """
    path = Path(path)
    data = _read_toml(path)
    _check_tables(path, data, DESIGN_SCHEMA)
    out: dict = {}
    for table, keys in DESIGN_SCHEMA.items():
        given = data.get(table)
        if not isinstance(given, dict):
            raise AssumptionsError(f"{path}: table [{table}] is missing")
        for key in given:
            renamed = renamed_key_error(table, key)
            if renamed:
                raise AssumptionsError(f"{path}: {renamed}")
            if key not in keys:
                raise AssumptionsError(f"{path}: unknown key {key!r} in [{table}]; allowed keys: " + ", ".join(keys))
        out[table] = {}
        for key, kind in keys.items():
            if key not in given:
                raise AssumptionsError(f"{path}: key {key!r} missing from [{table}]")
            raw = given[key]
            where = f"[{table}] {key}"
            if kind == "choice":
                if raw not in CHOICES[key]:
                    raise AssumptionsError(f"{path}: {where} = {raw!r}; allowed: " + ", ".join(map(repr, CHOICES[key])))
                out[table][key] = raw
            elif kind == "limit":
                out[table][key] = _limit(path, where, raw)
            elif kind.startswith("vector"):
                n = int(kind.split(":")[1])
                if not isinstance(raw, list) or len(raw) != n:
                    raise AssumptionsError(f"{path}: {where} = {raw!r}; allowed: a list of {n} numbers")
                if kind.startswith("vector-limit:"):
                    out[table][key] = [_limit(path, f"{where}[{i}]", v) for i, v in enumerate(raw)]
                    continue
                out[table][key] = [_number(path, f"{where}[{i}]", v) for i, v in enumerate(raw)]
                if kind.startswith("vector>=0:"):
                    for i, v in enumerate(out[table][key]):
                        why = rule_error(f"{where}[{i}]", v, ">= 0")
                        if why:
                            raise AssumptionsError(f"{path}: {why}")
            else:
                value = _number(path, where, raw)
                why = rule_error(where, value, RULES[kind])
                if why:
                    raise AssumptionsError(f"{path}: {why}")
                out[table][key] = value
    why = hold_error(out["simulation"]["dt"], out["wind"]["period"])
    if why:
        raise AssumptionsError(f"{path}: [simulation] dt and [wind] period: {why}")
    if out["reference"]["c_1"] > out["reference"]["c_2"]:
        raise AssumptionsError(
            f"{path}: [reference] c_1 = {out['reference']['c_1']} > c_2 = "
            f"{out['reference']['c_2']}; gauss2mf needs c_1 <= c_2"
        )
    return out
