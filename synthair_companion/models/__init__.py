"""Vehicle force models: specific force in body FRD as a function of the air-relative
body velocity and the actuator inputs (paper Section IV, Eq. 5-32)."""

from synthair_companion.models.force_model import ForceModel, ModelInputs, build_force_model

__all__ = ["ForceModel", "ModelInputs", "build_force_model"]
