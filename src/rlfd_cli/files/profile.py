"""Patient profiles: the validated YAML that sets F_max, k_max and tau (paper Table I).

Example (``profiles/paper.yaml``)::

    patient_id: P-0001      # pseudonymous code: letters, digits, '-' and '_' only
    f_max: 10.0             # N, the patient's maximum interaction force
    k_max: 1800.0           # N/m, the maximum stiffness the robot may render
    tau: 0.15               # s, damping time constant: c = tau * k (eq. 11)
    notes: free text, optional (no identifying information)
    k_floor: 100.0          # N/m, optional: adaptive assistance (rlfd adapt) never goes lower
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator

from rlfd_cli.files.yaml_input import load_mapping, validate
from rlfd_cli.identifiers import ID_PATTERN, PLAIN_TEXT
from rlfd_cli.model.adaptation import DEFAULT_K_FLOOR


class Profile(BaseModel):
    """A patient's controller limits. Units: N, N/m, s."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)

    patient_id: Annotated[str, Field(pattern=ID_PATTERN, description="pseudonymous code")]
    # 100 N is above any voluntary interaction force a planar upper-limb rehabilitation handle
    # is meant to take (the paper uses 10 N); a larger value is almost surely a unit mistake.
    # At least 0.1 N: below that a patient's force is lost in the force sensor's noise.
    f_max: Annotated[float, Field(ge=0.1, le=100, description="N, maximum patient force")]
    # Impedance-controlled rehabilitation robots render at most a few kN/m stably (the paper
    # uses 1800 N/m); 10 kN/m is beyond any therapeutic use.
    # At least 1 N/m: a softer cap renders no assistance (and 1/k must stay finite).
    k_max: Annotated[float, Field(ge=1, le=10_000, description="N/m, stiffness cap")]
    # At least 5 control ticks (1 ms) so the impedance model is resolved at 1 kHz; at most 2 s,
    # slower than which the assistance could not follow a reaching movement of ~10 s.
    tau: Annotated[float, Field(ge=0.005, le=2.0, description="s, damping time constant")]
    notes: Annotated[str | None, Field(max_length=2000, pattern=PLAIN_TEXT)] = None
    # Optional floor of adapted assistance (rlfd adapt; default 100 N/m, or k_max if lower):
    # at least 1 N/m like k_max, and never above k_max (adaptation only lowers stiffness).
    k_floor: Annotated[float | None, Field(ge=1, le=10_000,
                                           description="N/m, floor of adapted stiffness")] = None

    @field_validator("k_floor")
    @classmethod
    def _floor_below_cap(cls, value: float | None, info: ValidationInfo) -> float | None:
        k_max = info.data.get("k_max")
        if value is not None and k_max is not None and value > k_max:
            raise ValueError(f"must not be above k_max ({k_max:g} N/m)")
        return value


def effective_floor(profile: Profile) -> float:
    """The profile's k_floor (N/m), or the default; never above k_max."""
    floor = profile.k_floor if profile.k_floor is not None else DEFAULT_K_FLOOR
    return float(min(floor, profile.k_max))


@dataclass(frozen=True)
class LoadedProfile:
    """A validated profile with the YAML text it came from (stored in sessions)."""

    profile: Profile
    text: str
    source: str


def load_profile(path: str | Path) -> LoadedProfile:
    """Read and validate a profile YAML file; errors name the file, line and field."""
    path = Path(path)
    text, data, lines = load_mapping(path, what="profile")
    return LoadedProfile(validate(Profile, data, path, lines), text, str(path))
