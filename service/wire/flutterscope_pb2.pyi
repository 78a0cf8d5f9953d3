from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class RunInfo(_message.Message):
    __slots__ = ("run_id", "modes", "dt", "dynamic_pressure", "velocity", "density", "reference_length", "mach", "mass", "damping", "stiffness", "source", "reference_frequency", "reference_damping_ratio", "reference_flutter_dynamic_pressure", "reference_flutter_frequency", "model_name", "description", "forced_motion")
    RUN_ID_FIELD_NUMBER: _ClassVar[int]
    MODES_FIELD_NUMBER: _ClassVar[int]
    DT_FIELD_NUMBER: _ClassVar[int]
    DYNAMIC_PRESSURE_FIELD_NUMBER: _ClassVar[int]
    VELOCITY_FIELD_NUMBER: _ClassVar[int]
    DENSITY_FIELD_NUMBER: _ClassVar[int]
    REFERENCE_LENGTH_FIELD_NUMBER: _ClassVar[int]
    MACH_FIELD_NUMBER: _ClassVar[int]
    MASS_FIELD_NUMBER: _ClassVar[int]
    DAMPING_FIELD_NUMBER: _ClassVar[int]
    STIFFNESS_FIELD_NUMBER: _ClassVar[int]
    SOURCE_FIELD_NUMBER: _ClassVar[int]
    REFERENCE_FREQUENCY_FIELD_NUMBER: _ClassVar[int]
    REFERENCE_DAMPING_RATIO_FIELD_NUMBER: _ClassVar[int]
    REFERENCE_FLUTTER_DYNAMIC_PRESSURE_FIELD_NUMBER: _ClassVar[int]
    REFERENCE_FLUTTER_FREQUENCY_FIELD_NUMBER: _ClassVar[int]
    MODEL_NAME_FIELD_NUMBER: _ClassVar[int]
    DESCRIPTION_FIELD_NUMBER: _ClassVar[int]
    FORCED_MOTION_FIELD_NUMBER: _ClassVar[int]
    run_id: str
    modes: _containers.RepeatedScalarFieldContainer[str]
    dt: float
    dynamic_pressure: float
    velocity: float
    density: float
    reference_length: float
    mach: float
    mass: _containers.RepeatedScalarFieldContainer[float]
    damping: _containers.RepeatedScalarFieldContainer[float]
    stiffness: _containers.RepeatedScalarFieldContainer[float]
    source: str
    reference_frequency: _containers.RepeatedScalarFieldContainer[float]
    reference_damping_ratio: _containers.RepeatedScalarFieldContainer[float]
    reference_flutter_dynamic_pressure: float
    reference_flutter_frequency: float
    model_name: str
    description: str
    forced_motion: bool
    def __init__(self, run_id: _Optional[str] = ..., modes: _Optional[_Iterable[str]] = ..., dt: _Optional[float] = ..., dynamic_pressure: _Optional[float] = ..., velocity: _Optional[float] = ..., density: _Optional[float] = ..., reference_length: _Optional[float] = ..., mach: _Optional[float] = ..., mass: _Optional[_Iterable[float]] = ..., damping: _Optional[_Iterable[float]] = ..., stiffness: _Optional[_Iterable[float]] = ..., source: _Optional[str] = ..., reference_frequency: _Optional[_Iterable[float]] = ..., reference_damping_ratio: _Optional[_Iterable[float]] = ..., reference_flutter_dynamic_pressure: _Optional[float] = ..., reference_flutter_frequency: _Optional[float] = ..., model_name: _Optional[str] = ..., description: _Optional[str] = ..., forced_motion: _Optional[bool] = ...) -> None: ...

class Sample(_message.Message):
    __slots__ = ("step", "time", "q", "qdot", "qddot", "force", "excitation")
    STEP_FIELD_NUMBER: _ClassVar[int]
    TIME_FIELD_NUMBER: _ClassVar[int]
    Q_FIELD_NUMBER: _ClassVar[int]
    QDOT_FIELD_NUMBER: _ClassVar[int]
    QDDOT_FIELD_NUMBER: _ClassVar[int]
    FORCE_FIELD_NUMBER: _ClassVar[int]
    EXCITATION_FIELD_NUMBER: _ClassVar[int]
    step: int
    time: float
    q: _containers.RepeatedScalarFieldContainer[float]
    qdot: _containers.RepeatedScalarFieldContainer[float]
    qddot: _containers.RepeatedScalarFieldContainer[float]
    force: _containers.RepeatedScalarFieldContainer[float]
    excitation: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, step: _Optional[int] = ..., time: _Optional[float] = ..., q: _Optional[_Iterable[float]] = ..., qdot: _Optional[_Iterable[float]] = ..., qddot: _Optional[_Iterable[float]] = ..., force: _Optional[_Iterable[float]] = ..., excitation: _Optional[_Iterable[float]] = ...) -> None: ...

class Estimate(_message.Message):
    __slots__ = ("step", "time", "frequency", "damping_ratio", "residual_rms", "identifiable", "model_name")
    STEP_FIELD_NUMBER: _ClassVar[int]
    TIME_FIELD_NUMBER: _ClassVar[int]
    FREQUENCY_FIELD_NUMBER: _ClassVar[int]
    DAMPING_RATIO_FIELD_NUMBER: _ClassVar[int]
    RESIDUAL_RMS_FIELD_NUMBER: _ClassVar[int]
    IDENTIFIABLE_FIELD_NUMBER: _ClassVar[int]
    MODEL_NAME_FIELD_NUMBER: _ClassVar[int]
    step: int
    time: float
    frequency: _containers.RepeatedScalarFieldContainer[float]
    damping_ratio: _containers.RepeatedScalarFieldContainer[float]
    residual_rms: float
    identifiable: bool
    model_name: str
    def __init__(self, step: _Optional[int] = ..., time: _Optional[float] = ..., frequency: _Optional[_Iterable[float]] = ..., damping_ratio: _Optional[_Iterable[float]] = ..., residual_rms: _Optional[float] = ..., identifiable: _Optional[bool] = ..., model_name: _Optional[str] = ...) -> None: ...

class Prediction(_message.Message):
    __slots__ = ("step", "time", "model_name", "n_modes", "dynamic_pressure", "damping_ratio", "frequency", "flutter_dynamic_pressure", "flutter_dynamic_pressure_low", "flutter_dynamic_pressure_high", "flutter_frequency", "identifiable", "converged", "reason", "current_frequency", "current_damping_ratio", "damping_ratio_low", "damping_ratio_high", "frequency_low", "frequency_high", "sweep", "flutter_point_only")
    STEP_FIELD_NUMBER: _ClassVar[int]
    TIME_FIELD_NUMBER: _ClassVar[int]
    MODEL_NAME_FIELD_NUMBER: _ClassVar[int]
    N_MODES_FIELD_NUMBER: _ClassVar[int]
    DYNAMIC_PRESSURE_FIELD_NUMBER: _ClassVar[int]
    DAMPING_RATIO_FIELD_NUMBER: _ClassVar[int]
    FREQUENCY_FIELD_NUMBER: _ClassVar[int]
    FLUTTER_DYNAMIC_PRESSURE_FIELD_NUMBER: _ClassVar[int]
    FLUTTER_DYNAMIC_PRESSURE_LOW_FIELD_NUMBER: _ClassVar[int]
    FLUTTER_DYNAMIC_PRESSURE_HIGH_FIELD_NUMBER: _ClassVar[int]
    FLUTTER_FREQUENCY_FIELD_NUMBER: _ClassVar[int]
    IDENTIFIABLE_FIELD_NUMBER: _ClassVar[int]
    CONVERGED_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    CURRENT_FREQUENCY_FIELD_NUMBER: _ClassVar[int]
    CURRENT_DAMPING_RATIO_FIELD_NUMBER: _ClassVar[int]
    DAMPING_RATIO_LOW_FIELD_NUMBER: _ClassVar[int]
    DAMPING_RATIO_HIGH_FIELD_NUMBER: _ClassVar[int]
    FREQUENCY_LOW_FIELD_NUMBER: _ClassVar[int]
    FREQUENCY_HIGH_FIELD_NUMBER: _ClassVar[int]
    SWEEP_FIELD_NUMBER: _ClassVar[int]
    FLUTTER_POINT_ONLY_FIELD_NUMBER: _ClassVar[int]
    step: int
    time: float
    model_name: str
    n_modes: int
    dynamic_pressure: _containers.RepeatedScalarFieldContainer[float]
    damping_ratio: _containers.RepeatedScalarFieldContainer[float]
    frequency: _containers.RepeatedScalarFieldContainer[float]
    flutter_dynamic_pressure: float
    flutter_dynamic_pressure_low: float
    flutter_dynamic_pressure_high: float
    flutter_frequency: float
    identifiable: bool
    converged: bool
    reason: str
    current_frequency: _containers.RepeatedScalarFieldContainer[float]
    current_damping_ratio: _containers.RepeatedScalarFieldContainer[float]
    damping_ratio_low: _containers.RepeatedScalarFieldContainer[float]
    damping_ratio_high: _containers.RepeatedScalarFieldContainer[float]
    frequency_low: _containers.RepeatedScalarFieldContainer[float]
    frequency_high: _containers.RepeatedScalarFieldContainer[float]
    sweep: str
    flutter_point_only: bool
    def __init__(self, step: _Optional[int] = ..., time: _Optional[float] = ..., model_name: _Optional[str] = ..., n_modes: _Optional[int] = ..., dynamic_pressure: _Optional[_Iterable[float]] = ..., damping_ratio: _Optional[_Iterable[float]] = ..., frequency: _Optional[_Iterable[float]] = ..., flutter_dynamic_pressure: _Optional[float] = ..., flutter_dynamic_pressure_low: _Optional[float] = ..., flutter_dynamic_pressure_high: _Optional[float] = ..., flutter_frequency: _Optional[float] = ..., identifiable: _Optional[bool] = ..., converged: _Optional[bool] = ..., reason: _Optional[str] = ..., current_frequency: _Optional[_Iterable[float]] = ..., current_damping_ratio: _Optional[_Iterable[float]] = ..., damping_ratio_low: _Optional[_Iterable[float]] = ..., damping_ratio_high: _Optional[_Iterable[float]] = ..., frequency_low: _Optional[_Iterable[float]] = ..., frequency_high: _Optional[_Iterable[float]] = ..., sweep: _Optional[str] = ..., flutter_point_only: _Optional[bool] = ...) -> None: ...

class Control(_message.Message):
    __slots__ = ("action", "reason", "step", "source")
    class Action(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
        __slots__ = ()
        ACTION_UNSPECIFIED: _ClassVar[Control.Action]
        STOP: _ClassVar[Control.Action]
        CONTINUE: _ClassVar[Control.Action]
    ACTION_UNSPECIFIED: Control.Action
    STOP: Control.Action
    CONTINUE: Control.Action
    ACTION_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    STEP_FIELD_NUMBER: _ClassVar[int]
    SOURCE_FIELD_NUMBER: _ClassVar[int]
    action: Control.Action
    reason: str
    step: int
    source: str
    def __init__(self, action: _Optional[_Union[Control.Action, str]] = ..., reason: _Optional[str] = ..., step: _Optional[int] = ..., source: _Optional[str] = ...) -> None: ...

class TrackerSettings(_message.Message):
    __slots__ = ("model", "fixed_lags", "predict_every", "estimate_every", "tolerance", "window", "prefilter", "instruments", "window_fraction", "predict_growth", "sweep", "grid_max_ratio", "drift_terms")
    MODEL_FIELD_NUMBER: _ClassVar[int]
    FIXED_LAGS_FIELD_NUMBER: _ClassVar[int]
    PREDICT_EVERY_FIELD_NUMBER: _ClassVar[int]
    ESTIMATE_EVERY_FIELD_NUMBER: _ClassVar[int]
    TOLERANCE_FIELD_NUMBER: _ClassVar[int]
    WINDOW_FIELD_NUMBER: _ClassVar[int]
    PREFILTER_FIELD_NUMBER: _ClassVar[int]
    INSTRUMENTS_FIELD_NUMBER: _ClassVar[int]
    WINDOW_FRACTION_FIELD_NUMBER: _ClassVar[int]
    PREDICT_GROWTH_FIELD_NUMBER: _ClassVar[int]
    SWEEP_FIELD_NUMBER: _ClassVar[int]
    GRID_MAX_RATIO_FIELD_NUMBER: _ClassVar[int]
    DRIFT_TERMS_FIELD_NUMBER: _ClassVar[int]
    model: str
    fixed_lags: _containers.RepeatedScalarFieldContainer[float]
    predict_every: int
    estimate_every: int
    tolerance: float
    window: int
    prefilter: float
    instruments: bool
    window_fraction: float
    predict_growth: float
    sweep: str
    grid_max_ratio: float
    drift_terms: int
    def __init__(self, model: _Optional[str] = ..., fixed_lags: _Optional[_Iterable[float]] = ..., predict_every: _Optional[int] = ..., estimate_every: _Optional[int] = ..., tolerance: _Optional[float] = ..., window: _Optional[int] = ..., prefilter: _Optional[float] = ..., instruments: _Optional[bool] = ..., window_fraction: _Optional[float] = ..., predict_growth: _Optional[float] = ..., sweep: _Optional[str] = ..., grid_max_ratio: _Optional[float] = ..., drift_terms: _Optional[int] = ...) -> None: ...
