"""Vehicle parameters (Sirene-class AUV by default) and the vehicle-file loader.

Shared by the plant (``sim_backend``) and the path-following law (``vehicle_agent``), which
uses the same model. Units are SI; frames as in the controller note: {B} x forward, y
starboard, z down; {I} North-East-Down.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from cpf.errors import VehicleFileError
from cpf.yamlfile import read_yaml_file

DEFAULT_VEHICLE_FILE = Path(__file__).resolve().parent.parent / "deploy" / "vehicles" / "sirene.yaml"


@dataclass(frozen=True, eq=False)
class VehicleParams:
    """Rigid-body and hydrodynamic parameters of one vehicle type (eqs. 1-2, section V.A).

    Arrays are read-only, shape (3,), and broadcast against a leading vehicle axis.
    """

    name: str
    W_N: float                 # weight m g [N]
    B_N: float                 # buoyancy rho g vol [N]
    M_kg: np.ndarray           # diag of M = M_RB + M_A [kg]
    J_kg_m2: np.ndarray        # diag of J = J_RB + J_A [kg m^2]
    D_lin: np.ndarray          # X_u, Y_v, Z_w [N s/m]
    D_quad: np.ndarray         # X_|u|u, Y_|v|v, Z_|w|w [N s^2/m^2]
    Dw_lin: np.ndarray         # K_p, M_q, N_r [N m s/rad]
    Dw_quad: np.ndarray        # K_|p|p, M_|q|q, N_|r|r [N m s^2/rad^2]
    r_B_m: np.ndarray          # centre of buoyancy in {B} [m]
    tau_u_max_N: float         # surge force limit [N]
    tau_q_max_N_m: float       # pitch torque limit [N m]
    tau_r_max_N_m: float       # yaw torque limit [N m]

    def __post_init__(self) -> None:
        for name in ("M_kg", "J_kg_m2", "D_lin", "D_quad", "Dw_lin", "Dw_quad", "r_B_m"):
            arr = np.array(getattr(self, name), dtype=float)
            if arr.shape != (3,) or not np.all(np.isfinite(arr)):
                raise VehicleFileError(f"{name}: expected 3 finite numbers, got {arr!r}")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def u_max(self) -> np.ndarray:
        """Actuator limits (|tau_u| [N], |tau_q| [N m], |tau_r| [N m]) as an array (3,)."""
        return np.array([self.tau_u_max_N, self.tau_q_max_N_m, self.tau_r_max_N_m])


class _Limits(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    tau_u_N: float = Field(gt=0)
    tau_q_N_m: float = Field(gt=0)
    tau_r_N_m: float = Field(gt=0)


Vec3 = tuple[float, float, float]


class VehicleFile(BaseModel):
    """Schema of a vehicle file (``deploy/vehicles/*.yaml``); unknown keys are refused."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    name: str
    dry_mass_kg: float = Field(gt=0)
    gravity_m_s2: float = Field(default=9.81, gt=0)
    displaced_mass_kg: float = Field(gt=0)
    M_kg: Vec3
    J_kg_m2: Vec3
    D_lin_N_s_m: Vec3
    D_quad_N_s2_m2: Vec3
    Dw_lin_N_m_s: Vec3
    Dw_quad_N_m_s2: Vec3
    r_B_m: Vec3
    limits: _Limits

    @field_validator("M_kg", "J_kg_m2")
    @classmethod
    def _positive(cls, value: Vec3) -> Vec3:
        if min(value) <= 0:
            raise ValueError("must be positive (a diagonal of a positive definite matrix)")
        return value

    @field_validator("D_lin_N_s_m", "D_quad_N_s2_m2", "Dw_lin_N_m_s", "Dw_quad_N_m_s2")
    @classmethod
    def _non_negative(cls, value: Vec3) -> Vec3:
        if min(value) < 0:
            raise ValueError("damping coefficients must be >= 0 (dissipative)")
        return value

    def to_params(self) -> VehicleParams:
        g = self.gravity_m_s2
        return VehicleParams(
            name=self.name,
            W_N=self.dry_mass_kg * g,
            B_N=self.displaced_mass_kg * g,
            M_kg=np.array(self.M_kg),
            J_kg_m2=np.array(self.J_kg_m2),
            D_lin=np.array(self.D_lin_N_s_m),
            D_quad=np.array(self.D_quad_N_s2_m2),
            Dw_lin=np.array(self.Dw_lin_N_m_s),
            Dw_quad=np.array(self.Dw_quad_N_m_s2),
            r_B_m=np.array(self.r_B_m),
            tau_u_max_N=self.limits.tau_u_N,
            tau_q_max_N_m=self.limits.tau_q_N_m,
            tau_r_max_N_m=self.limits.tau_r_N_m,
        )


def format_validation_error(err: ValidationError, prefix: str = "",
                            hidden: frozenset[str] = frozenset(),
                            mappings: frozenset[str] = frozenset()) -> str:
    """All problems on one line: ``key.path: reason; ...``. Location parts in ``hidden``
    (union tags, synthetic levels) are left out so keys read as written in the file, except
    right after a field named in ``mappings`` (there the part is a key the file chose, such as
    a path template named ``helix``)."""
    lines = []
    for item in err.errors():
        loc = [str(part) for part in item["loc"]]
        key = ".".join(part for n, part in enumerate(loc)
                       if part not in hidden or (n > 0 and loc[n - 1] in mappings))
        if prefix:
            key = f"{prefix}.{key}" if key else prefix
        msg = item["msg"].removeprefix("Value error, ")
        if item["type"] == "extra_forbidden":
            msg = "unknown key"
        elif item["type"] in ("union_tag_invalid", "union_tag_not_found"):
            ctx = item.get("ctx") or {}     # a discriminated union: name the tag and the choices
            tag = str(ctx.get("discriminator", "type")).strip("'")
            key = f"{key}.{tag}" if key else tag
            expected = str(ctx.get("expected_tags", "")).replace("'", "")
            msg = (f"{ctx.get('tag')!r} is not one of {expected}" if item["type"] == "union_tag_invalid"
                   else "missing" + (f" (one of {expected})" if expected else ""))
        lines.append(f"{key}: {msg}" if key else msg)
    return "; ".join(lines)


def load_vehicle_file(path: str | Path = DEFAULT_VEHICLE_FILE) -> VehicleParams:
    """Read and validate a vehicle file; raises VehicleFileError naming the key and reason."""
    path = Path(path)
    raw = read_yaml_file(path, "vehicle file", VehicleFileError)
    if not isinstance(raw, dict):
        raise VehicleFileError(f"vehicle file {path}: expected a mapping at the top level")
    try:
        return VehicleFile.model_validate(raw).to_params()
    except ValidationError as exc:
        raise VehicleFileError(f"vehicle file {path}: {format_validation_error(exc)}") from None
