"""Base state estimators behind one interface (:mod:`.base`): the contact-aware EKF (:mod:`.ekf`) and, in
their own modules, the factor-graph back ends; the shared measurement models in :mod:`.models`."""
from .base import (
    COV_COLUMNS,
    ESTIMATOR_MODULES,
    EstimationError,
    Estimator,
    EstimatorInputs,
    ImuSample,
    InitialState,
    KinematicsSample,
    Trajectory,
    available_estimators,
    get_estimator,
    initial_state,
    iter_samples,
    prepare_inputs,
    register_estimator,
)
from .models import LegKinematics, NoiseParams, contact_scale

__all__ = ["COV_COLUMNS", "ESTIMATOR_MODULES", "EstimationError", "Estimator", "EstimatorInputs", "ImuSample",
           "InitialState", "KinematicsSample", "LegKinematics", "NoiseParams", "Trajectory", "available_estimators",
           "contact_scale", "get_estimator", "initial_state", "iter_samples", "prepare_inputs",
           "register_estimator"]

