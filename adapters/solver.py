"""Publish a run from a solver driven by Python (a pysu2 loop, SHARPy, your own code).

A thin layer over :class:`~flutterscope.adapters.publisher.RunPublisher`, which does the
protocol (session, liveliness token, ``info`` queryable, lossless publishers, the control
subscriber). This module adds what a solver loop wants instead of protobuf: the run
description from arrays, with shapes checked once (:func:`run_info`), and one call per
time step with arrays and automatic step numbers (:meth:`SolverRun.publish_step`)::

    from flutterscope.adapters.solver import SolverRun, run_info

    info = run_info(
        run_id="my-wing", modes=("plunge", "pitch"), dt=1e-3,
        mass=M, damping=D, stiffness=K,                  # (n_modes, n_modes) each, SI
        velocity=V, density=rho, reference_length=b,     # dynamic_pressure derived
    )
    with SolverRun(info) as run:
        while not run.stop_requested:                    # the service's stop decision
            solver.step()
            run.publish_step(solver.time, q=..., qdot=..., qddot=...,
                             force=f_aero, excitation=f_applied)

``force`` is the generalized aerodynamic force only, work-conjugate to ``q`` (docs/method.md
§1); an applied excitation goes in ``excitation``, never into ``force``. Publish ``qddot``
when the solver has it: without it the rational model has no apparent-mass term. The
command-line adapters (``flutterscope attach``) publish through this class as well.
"""

from __future__ import annotations

import numpy as np
from flutterscope.adapters.publisher import RunPublisher
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.codec import RejectedMessage, make_sample, validate_info, validate_sample

#: A ``dynamic_pressure`` given to :func:`run_info` within this of ``density * velocity**2 /
#: 2`` (relative) is taken as that, written exactly; the wire's own check is 1e-9
#: (:class:`~flutterscope.ident.data.RunCondition`), which a value rounded to 7 digits fails.
DYNAMIC_PRESSURE_TOLERANCE = 1e-6


def run_info(
    *,
    run_id: str,
    modes,
    dt: float,
    mass,
    damping,
    stiffness,
    velocity: float,
    density: float,
    reference_length: float,
    dynamic_pressure: float | None = None,
    mach: float | None = None,
    source: str = "python",
    model_name: str = "",
    description: str = "",
    reference_frequency=None,
    reference_damping_ratio=None,
    reference_flutter_dynamic_pressure: float | None = None,
    reference_flutter_frequency: float | None = None,
    forced_motion: bool = False,
) -> pb.RunInfo:
    """The RunInfo of a run, from arrays, checked as the service checks it.

    Parameters
    ----------
    run_id : str
        Letters, digits, ``_ . -``.
    modes : sequence of str, length n_modes
        Names of the generalized coordinates.
    dt : float
        Time step of the samples [s].
    mass, damping, stiffness : array_like, shape (n_modes, n_modes)
        Generalized structure [kg], [kg/s], [N/m] (SI, generalized).
    velocity, density, reference_length : float
        Flight condition of the run [m/s], [kg/m^3], and the length ``b`` of
        ``k = omega b / V`` [m] (usually the semichord; docs/method.md §1.1).
    dynamic_pressure : float, optional
        ``density * velocity**2 / 2`` [Pa]; derived when omitted. A value within
        :data:`DYNAMIC_PRESSURE_TOLERANCE` (relative) of it is taken as it.
    mach : float or None
    source, model_name, description : str
        Free text: which solver, which case, which settings.
    reference_frequency, reference_damping_ratio : array_like, shape (n_modes,), optional
        The exact modes at this dynamic pressure, for a solver that knows them [rad/s], [-];
        ``analyze`` and the view show them beside the identified ones.
    reference_flutter_dynamic_pressure, reference_flutter_frequency : float, optional
        The exact flutter point at this run's velocity (density varied) [Pa], [rad/s];
        ``analyze`` prints the prediction's error against it.
    forced_motion : bool
        The solver moved the structure along a prescribed motion (a forced-motion run):
        ``mass, damping, stiffness`` are the coupled system's, for the prediction only.

    Raises
    ------
    ValueError
        A matrix or reference vector of the wrong shape, a dynamic pressure that disagrees
        with ``density * velocity**2 / 2``, or anything else the service would refuse
        (:func:`~flutterscope.wire.codec.validate_info`); the message names the field.
    """
    modes = [str(name) for name in modes]
    n_modes = len(modes)
    info = pb.RunInfo(
        run_id=run_id,
        modes=modes,
        dt=float(dt),
        velocity=float(velocity),
        density=float(density),
        reference_length=float(reference_length),
        source=source,
        model_name=model_name,
        description=description,
        forced_motion=bool(forced_motion),
    )
    for name, value in (("mass", mass), ("damping", damping), ("stiffness", stiffness)):
        matrix = np.asarray(value, dtype=float)
        if matrix.shape != (n_modes, n_modes):
            raise ValueError(
                f"Incompatible dimensions of the {name} matrix; expected ({n_modes}, {n_modes}) "
                f"(one row and column per mode) but found {matrix.shape}"
            )
        getattr(info, name).extend(matrix.ravel().tolist())
    expected = 0.5 * float(density) * float(velocity) ** 2
    if dynamic_pressure is None:
        dynamic_pressure = expected
    elif not np.isfinite(expected):
        pass  # validate_info names the velocity or density
    elif abs(float(dynamic_pressure) - expected) <= DYNAMIC_PRESSURE_TOLERANCE * abs(expected):
        dynamic_pressure = expected
    else:
        raise RejectedMessage(
            "invalid_info",
            f"RunInfo.dynamic_pressure: expected density * velocity**2 / 2 = {expected!r} [Pa] "
            f"to {DYNAMIC_PRESSURE_TOLERANCE:g} relative (or none: derived); found "
            f"{float(dynamic_pressure)!r}",
        )
    info.dynamic_pressure = float(dynamic_pressure)
    for name, value in (("reference_frequency", reference_frequency),
                        ("reference_damping_ratio", reference_damping_ratio)):
        if value is None:
            continue
        vector = np.asarray(value, dtype=float)
        if vector.shape != (n_modes,):
            raise ValueError(f"{name}: expected shape ({n_modes},) (one value per mode); found "
                             f"{vector.shape}")
        getattr(info, name).extend(vector.tolist())
    if reference_flutter_dynamic_pressure is not None:
        info.reference_flutter_dynamic_pressure = float(reference_flutter_dynamic_pressure)
    if reference_flutter_frequency is not None:
        info.reference_flutter_frequency = float(reference_flutter_frequency)
    if mach is not None:
        info.mach = float(mach)
    return validate_info(info)


class SolverRun:
    """One run published step by step (see the module docstring).

    Parameters
    ----------
    info : RunInfo
        From :func:`run_info`; validated by RunPublisher.
    **publisher_options
        Passed to :class:`RunPublisher` (``session``, ``config_file``, ``role``, ``port``,
        ``wait_for_subscriber``).

    Attributes
    ----------
    n_modes : int
    next_step : int
        Step number the next :meth:`publish_step` gets (0 first).
    """

    def __init__(self, info: pb.RunInfo, **publisher_options):
        self.publisher = RunPublisher(info, **publisher_options)
        self.n_modes = len(info.modes)
        self.next_step = 0

    def __enter__(self) -> SolverRun:
        self.publisher.__enter__()
        return self

    def __exit__(self, *exc_info) -> None:
        self.publisher.__exit__(*exc_info)

    @property
    def stop_requested(self) -> bool:
        """True once the service sent STOP for this run (its answer has converged)."""
        return self.publisher.stop_requested

    @property
    def control(self) -> pb.Control | None:
        """The last Control message received (its ``reason`` says why)."""
        return self.publisher.control

    def publish_step(
        self,
        time: float,
        *,
        q,
        qdot=None,
        force=None,
        qddot=None,
        excitation=None,
    ) -> pb.Sample:
        """Publish one time step and return the Sample sent.

        Parameters
        ----------
        time : float
            Solver time [s].
        q : array_like, shape (n_modes,)
            Generalized coordinates.
        qdot, force, qddot, excitation : array_like, shape (n_modes,), optional
            Rates and accelerations (the coordinates' units per s and per s^2), generalized
            aerodynamic force and applied generalized force (work-conjugate to ``q``, e.g. N
            for a plunge in m, N m for a pitch in rad). The identification needs ``qdot``
            and ``force``.

        Raises
        ------
        ValueError
            A vector of another shape, or a value that is not finite (NaN or infinity, as a
            solver that diverged gives): nothing is sent, and the step is not used up.
        """
        vectors = {"q": q, "qdot": qdot, "force": force, "qddot": qddot, "excitation": excitation}
        for name, value in vectors.items():
            if value is not None and np.shape(value) != (self.n_modes,):
                raise ValueError(
                    f"{name}: expected shape ({self.n_modes},) (one value per mode) but found "
                    f"{np.shape(value)}"
                )
        sample = make_sample(self.next_step, time, **vectors)
        # every subscriber would refuse it (a value that is not finite), and its step be a
        # gap: said here, in the solver's loop, before anything is sent
        try:
            validate_sample(sample, self.n_modes)
        except RejectedMessage as rejection:
            when = f" at t = {time:g} s" if np.isfinite(time) else ""  # (else its own detail)
            raise ValueError(f"{rejection.detail}{when} (has the solver diverged?): not sent"
                             ) from None
        self.publisher.publish_encoded(sample.SerializeToString(), self.next_step)
        self.next_step += 1
        return sample
