"""Exponentially weighted recursive least squares in square-root form: per block of rows
(:class:`BlockRecursiveLeastSquares`, the square-root information factor, what the models
fit by) and per row (:class:`RecursiveLeastSquares`, Potter's form, described here).

The regression ``y_k = Theta phi_k + e_k`` has ``n_outputs`` outputs that share one
regressor ``phi_k`` (docs/method.md §6). The cost::

    J(Theta) = sum_k lambda^(n-k) |y_k - Theta phi_k|^2  +  lambda^n |Theta diag(sqrt(delta))|^2

is minimized by ``Theta = Y W Phi^T (Phi W Phi^T + lambda^n diag(delta))^-1``: batch least
squares with a tiny ridge ``delta`` (the prior information, ``prior_information``). Because
the regressor is shared, the covariance ``P = (Phi W Phi^T + lambda^n diag(delta))^-1`` and the
gain are the same for every output: one gain update serves them all.

``P`` is never stored, only a square root ``S`` with ``P = S S^T`` (Potter 1963; Bierman,
*Factorization Methods for Discrete Sequential Estimation*, 1977, ch. V). One update with
``f = S^T phi`` and ``alpha = lambda + f^T f``::

    K  = S f / alpha                                 gain, shape (n_parameters,)
    S <- (S - S f f^T / (alpha + sqrt(lambda alpha))) / sqrt(lambda)

gives exactly ``P <- (P - P phi phi^T P / (lambda + phi^T P phi)) / lambda``. ``S S^T`` is
symmetric and positive semi-definite by construction, and the factor multiplying ``S`` has
eigenvalues 1 and ``sqrt(lambda / alpha) > 0``, so ``S`` stays non-singular: ``P`` stays
symmetric positive definite over any number of updates, which the plain covariance update
does not guarantee in floating point.

The minimized cost is carried along exactly (Haykin, *Adaptive Filter Theory*, RLS
chapter): ``J_n = lambda J_(n-1) + e_prior e_post^T`` with ``e_post = e_prior lambda/alpha``.

In the code ``S^T`` and ``Theta`` are one stacked block ``[S^T; Theta]``: ``f`` and the
prediction ``Theta phi`` are one product with ``phi``, and the Potter step
``S^T <- S^T - f (S f)^T / (alpha + sqrt(lambda alpha))`` and the gain step
``Theta <- Theta + e (S f)^T / alpha`` share the right factor ``(S f)^T``, so both are one
rank-1 update. With BLAS on preallocated buffers a 24-regressor, 4-output update is about
ten calls (``bench/bench_ident_rls.py``).
"""

from __future__ import annotations

import logging
from math import sqrt

import numpy as np
from flutterscope.validation import validate_count, validate_fraction
from scipy.linalg import solve_triangular as _solve_triangular
from scipy.linalg.blas import dcopy as _dcopy
from scipy.linalg.blas import ddot as _ddot
from scipy.linalg.blas import dgemv as _dgemv
from scipy.linalg.blas import dger as _dger
from scipy.linalg.blas import dscal as _dscal
from scipy.linalg.lapack import dgeqrf as _dgeqrf
from scipy.linalg.lapack import dgeqrf_lwork as _dgeqrf_lwork

logger = logging.getLogger(__name__)

#: Rows of one QR of :class:`BlockRecursiveLeastSquares`. Fewer than OpenBLAS's threshold
#: for a multithreaded ``dgeqrf``: at 24 + 4 columns, 128-256 rows took 0.36-0.45 us a row,
#: 300 rows 2.0 and 400 rows 15 (threads contending on a loaded 2-core machine; 0.43-0.49
#: with one thread).
BLOCK_ROWS = 128


class SharedRegressorFit:
    """What every shared-regressor fit has: options, prior and the covariance of ``Theta``.

    A subclass keeps ``sqrt_covariance_`` (``S`` with ``covariance_ = S S^T`` the factor
    ``P`` of the parameter covariance: the inverse information for least squares, the
    sandwich for instrumental variables), ``residual_cost_``, ``effective_samples_`` and
    ``n_samples_seen_``, and defines ``reset``; the parameter covariance
    ``kron(residual_variance_, S S^T)`` follows from them alike for
    :class:`RecursiveLeastSquares` and the instrumental-variable fit
    (:mod:`flutterscope.ident.iv`). ``__init__`` checks and stores the options of
    :class:`RecursiveLeastSquares` (its docstring gives them), then calls ``reset``.
    """

    def __init__(
        self,
        *,
        n_parameters: int,
        n_outputs: int,
        forgetting_factor: float = 1.0,
        prior_information: float = 1e-8,
    ) -> None:
        owner = type(self).__name__
        self.n_parameters = validate_count(n_parameters, f"{owner}.n_parameters")
        self.n_outputs = validate_count(n_outputs, f"{owner}.n_outputs")
        self.forgetting_factor = validate_fraction(forgetting_factor, f"{owner}.forgetting_factor")
        prior = np.broadcast_to(np.asarray(prior_information, dtype=float), (self.n_parameters,))
        if not np.all(np.isfinite(prior) & (prior > 0)):
            raise ValueError(
                f"{owner}.prior_information: expected finite numbers > 0 [-] (a scalar or one "
                f"per parameter); found {prior_information!r}"
            )
        self.prior_information = prior.copy()
        self.reset()

    def weakness(self, tolerance: float) -> tuple[str, float] | None:
        """Why the coefficients are undetermined although the regressors' information is
        not, with the measure compared with ``tolerance``; None (least squares: never)."""
        return None

    def update_many(self, regressors: np.ndarray, targets: np.ndarray) -> SharedRegressorFit:
        """``update`` for each row in order: shapes (n, n_parameters) and (n, n_outputs)."""
        regressors, targets = self._checked_rows(regressors, targets)
        for regressor, target in zip(regressors, targets, strict=True):
            self.update(regressor, target)
        return self

    def _check_row(self, regressor: np.ndarray, target: np.ndarray) -> None:
        """Raise unless one row's ``regressor`` and ``target`` have the fit's lengths."""
        if len(regressor) != self.n_parameters or len(target) != self.n_outputs:
            raise ValueError(
                f"{type(self).__name__}.update: expected a regressor of {self.n_parameters} "
                f"values and a target of {self.n_outputs}; found {len(regressor)} and "
                f"{len(target)}"
            )

    def _checked_rows(self, regressors: np.ndarray,
                      targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``regressors`` and ``targets`` as float arrays, raising unless their shapes are
        (n, n_parameters) and (n, n_outputs)."""
        regressors = np.asarray(regressors, dtype=float)
        targets = np.asarray(targets, dtype=float)
        expected = (regressors.shape[0], self.n_outputs)
        if regressors.ndim != 2 or regressors.shape[1] != self.n_parameters:
            raise ValueError(
                f"regressors: expected shape (n, {self.n_parameters}); found {regressors.shape}"
            )
        if targets.shape != expected:
            raise ValueError(f"targets: expected shape {expected}; found {targets.shape}")
        return regressors, targets

    @property
    def covariance_(self) -> np.ndarray:
        """``P = S S^T``, shape (n_parameters, n_parameters): inverse information."""
        return self.sqrt_covariance_ @ self.sqrt_covariance_.T

    @property
    def prior_weight_(self) -> np.ndarray:
        """``lambda^n delta``: what is left of the prior in the information, (n_parameters,)."""
        return self.prior_information * self.forgetting_factor**self.n_samples_seen_

    @property
    def degrees_of_freedom_(self) -> float:
        """``n_eff - n_parameters``: the residual's degrees of freedom, > 0 once the residual
        variance exists."""
        return self.effective_samples_ - self.n_parameters

    @property
    def residual_variance_(self) -> np.ndarray:
        """Residual covariance ``J / (n_eff - n_parameters)``, shape (n_outputs, n_outputs).

        Raises ``ValueError`` while there are not more samples than parameters.
        """
        degrees_of_freedom = self.degrees_of_freedom_
        if degrees_of_freedom <= 0:
            raise ValueError(
                f"residual variance: expected more than {self.n_parameters} effective samples; "
                f"found {self.effective_samples_:.1f}"
            )
        return self.residual_cost_ / degrees_of_freedom

    @property
    def parameter_covariance_(self) -> np.ndarray:
        """Covariance of ``vec(Theta)`` (row-major), ``kron(residual_variance_, P)``.

        Shape (n_outputs * n_parameters, n_outputs * n_parameters).
        """
        return np.kron(self.residual_variance_, self.covariance_)

    def parameter_covariance_factor(self) -> np.ndarray:
        """``L`` with ``L L^T = parameter_covariance_``: ``kron(chol(Sigma_e), S)``.

        Its columns are one-standard-deviation directions of ``vec(Theta)`` (row-major),
        shape (n_outputs * n_parameters, n_outputs * n_parameters).
        """
        return np.kron(*self.parameter_covariance_factors())

    def parameter_covariance_factors(self) -> tuple[np.ndarray, np.ndarray]:
        """The two factors ``R, S`` of :meth:`parameter_covariance_factor` ``= kron(R, S)``:
        ``R R^T = Sigma_e``, shape (n_outputs, n_outputs), and ``S``, shape (n_parameters,
        n_parameters). ``g^T L`` is ``R^T G S`` for ``g = vec(G)``: two small products
        instead of one with the Kronecker product.
        """
        residual = self.residual_variance_
        # eigh instead of cholesky: a noise-free fit may have a singular residual covariance.
        values, vectors = np.linalg.eigh(residual)
        return vectors * np.sqrt(np.clip(values, 0.0, None)), self.sqrt_covariance_


class RecursiveLeastSquares(SharedRegressorFit):
    """Shared-regressor RLS with forgetting, Potter square-root covariance.

    Parameters
    ----------
    n_parameters : int
        Length of the regressor ``phi``.
    n_outputs : int
        Number of outputs ``y`` that share the regressor.
    forgetting_factor : float, default 1.0
        ``lambda`` in (0, 1]; 1 weights every sample equally (no forgetting).
    prior_information : float or ndarray, shape (n_parameters,), default 1e-8
        ``delta``: the initial information ``diag(delta)`` (initial covariance
        ``diag(1 / delta)``), a ridge that keeps never-excited directions finite. Its weight
        decays as ``lambda^n``; with ``lambda = 1`` it stays, and
        :func:`batch_least_squares` with the same ``ridge`` reproduces the estimate. Keep it
        ~1e-12 of the data's information per regressor: much smaller costs accuracy in
        the square root's first updates, much larger biases the estimate.

    Attributes
    ----------
    coefficients_ : ndarray, shape (n_outputs, n_parameters)
        ``Theta``.
    sqrt_covariance_ : ndarray, shape (n_parameters, n_parameters)
        ``S`` with ``covariance_ = S S^T``.
    residual_cost_ : ndarray, shape (n_outputs, n_outputs)
        Weighted sum of residual outer products at the current estimate, ``J``.
    n_samples_seen_ : int
        Number of updates.
    effective_samples_ : float
        ``sum_k lambda^(n-k)``; equals ``n_samples_seen_`` when ``lambda = 1``.
    """

    def reset(self) -> RecursiveLeastSquares:
        """Forget every sample: back to the prior."""
        n = self.n_parameters
        # One Fortran-ordered block [S^T; Theta], shape (n_parameters + n_outputs,
        # n_parameters): S^T phi and Theta phi are one matrix-vector product, and the Potter
        # step of S^T and the gain step of Theta share the right factor (S f)^T, so both are
        # one BLAS rank-1 update (dger, in place; it needs Fortran order to avoid a copy).
        self._state = np.zeros((n + self.n_outputs, n), order="F")
        self._state[:n] = np.diag(1.0 / np.sqrt(self.prior_information))
        self.residual_cost_ = np.zeros((self.n_outputs, self.n_outputs), order="F")
        # Scratch vector of update(), written in place by BLAS. (Its parts are sliced per
        # call, not stored as views: a deep copy or pickle would cut a stored view loose.)
        self._work = np.zeros(n + self.n_outputs)
        self.n_samples_seen_ = 0
        self.effective_samples_ = 0.0
        return self

    @property
    def coefficients_(self) -> np.ndarray:
        """``Theta``, shape (n_outputs, n_parameters) (a read-only view of the state)."""
        view = self._state[self.n_parameters :]
        view.flags.writeable = False
        return view

    @property
    def sqrt_covariance_(self) -> np.ndarray:
        """``S``, shape (n_parameters, n_parameters), ``covariance_ = S S^T`` (read-only view)."""
        view = self._state[: self.n_parameters].T
        view.flags.writeable = False
        return view

    def update(self, regressor: np.ndarray, target: np.ndarray) -> RecursiveLeastSquares:
        """One sample: ``regressor`` shape (n_parameters,), ``target`` shape (n_outputs,).

        The hot path of online identification (one call per sample), hence BLAS level 1-2
        calls on preallocated buffers: a numpy call costs 0.3-0.7 us against 0.1-0.4 us for
        the BLAS wrapper, and at 24 regressors the call overhead is most of the time.
        The BLAS wrappers get positional arguments because f2py parses keywords ~0.3 us
        slower; the positions are spelled out in the comments.
        """
        self._check_row(regressor, target)
        lam = self.forgetting_factor
        state = self._state
        work = self._work
        f, tail = work[: self.n_parameters], work[self.n_parameters :]
        # work = [S^T; Theta] phi = [f; Theta phi]   (dgemv alpha, a, x, beta, y, offx, incx,
        # offy, incy, trans, overwrite_y: in place into work)
        _dgemv(1.0, state, regressor, 0.0, work, 0, 1, 0, 1, 0, 1)
        error = target - tail  # a-priori residual e
        alpha = lam + _ddot(f, f)
        _dscal(0.0, tail)
        # S f = P phi = [S, Theta^T] [f; 0]   (the same positions, trans = 1, a new vector)
        s_f = _dgemv(1.0, state, work, 0.0, None, 0, 1, 0, 1, 1)
        # Potter, transposed: S^T <- S^T - gamma f (S f)^T, gamma = 1 / (alpha + sqrt(lam alpha));
        # gain K = P phi / alpha: Theta <- Theta + e (S f)^T / alpha. Both are one rank-1
        # update of the block: (1 / alpha) [-gamma alpha f; e] (S f)^T.
        _dscal(-alpha / (alpha + sqrt(lam * alpha)), f)
        _dcopy(error, tail)
        # (dger alpha, x, y, incx, incy, a, overwrite_x, overwrite_y, overwrite_a: in place)
        _dger(1.0 / alpha, work, s_f, 1, 1, state, 0, 0, 1)
        if lam != 1.0:  # (the common case lam = 1 skips the decays)
            state[: self.n_parameters] *= 1.0 / sqrt(lam)
            self.residual_cost_ *= lam
        # J <- lam J + e_prior e_post^T, e_post = e_prior lam / alpha
        _dger(lam / alpha, error, error, 1, 1, self.residual_cost_, 0, 0, 1)
        self.effective_samples_ = lam * self.effective_samples_ + 1.0
        self.n_samples_seen_ += 1
        return self

    @property
    def information_diagonal_(self) -> np.ndarray:
        """``diag(Phi W Phi^T)`` without the prior, shape (n_parameters,): excitation per regressor.

        A regressor that was always zero keeps its row of ``S`` untouched, so its entry is
        exactly 0.
        """
        inverse_root = np.linalg.inv(self.sqrt_covariance_)
        return np.einsum("ij,ij->j", inverse_root, inverse_root) - self.prior_weight_

    @property
    def information_(self) -> np.ndarray:
        """``P^-1 = Phi W Phi^T + diag(lambda^n delta)``, shape (n_parameters, n_parameters)."""
        inverse_root = np.linalg.inv(self.sqrt_covariance_)
        return inverse_root.T @ inverse_root


class BlockRecursiveLeastSquares(SharedRegressorFit):
    """Shared-regressor RLS in square-root information form, one QR per block of rows.

    The same cost and estimate as :class:`RecursiveLeastSquares` (module docstring), kept as
    the upper triangular factor ``R`` of the weighted, prior-augmented ``[Phi Y]``:
    ``R^T R = [Phi Y]^T W [Phi Y] + diag(lambda^n delta, 0)``, so that with
    ``R = [[R11, R12], [0, R22]]`` (blocks of n_parameters and n_outputs)::

        P = (R11^T R11)^-1,   Theta^T = R11^-1 R12,   J = R22^T R22

    (Bierman 1977, ch. V, the square-root information filter). The rows are taken into
    blocks of ``block_rows`` counted from the first row since ``reset``; each complete block
    is one LAPACK call, the QR of ``R`` stacked on the block's rows
    ``qr([lambda^(B/2) R; diag(lambda^((B-1-i)/2)) [phi_i y_i]])``, whose triangle is the new
    ``R``. A block still incomplete is held; what is read (coefficients, covariance, cost,
    information) comes from ``R`` and the held rows by the same QR, without changing the
    factor. So the partition into blocks is a function of the row count alone: feeding the
    same rows in any chunks, and reading results at any points, gives the same numbers bit
    for bit. The factor is orthogonally transformed, never inverted or squared, so ``P`` is
    symmetric positive definite by construction.

    Parameters
    ----------
    n_parameters, n_outputs, forgetting_factor, prior_information
        As for :class:`RecursiveLeastSquares`.
    block_rows : int, default BLOCK_ROWS
        ``B``, the rows of one QR.

    Attributes
    ----------
    coefficients_, sqrt_covariance_, residual_cost_, n_samples_seen_, effective_samples_
        As for :class:`RecursiveLeastSquares` (``sqrt_covariance_`` is ``R11^-1``, another
        square root of the same ``P`` than Potter's).
    """

    def __init__(self, *, block_rows: int = BLOCK_ROWS, **options) -> None:
        self.block_rows = validate_count(block_rows, f"{type(self).__name__}.block_rows")
        super().__init__(**options)

    def reset(self) -> BlockRecursiveLeastSquares:
        """Forget every sample: back to the prior."""
        n, width = self.n_parameters, self.n_parameters + self.n_outputs
        # One Fortran-ordered stack [R; rows of the block], QR'd in place (dgeqrf needs
        # Fortran order to avoid a copy).
        self._stack = np.zeros((width + self.block_rows, width), order="F")
        self._stack[:n, :n] = np.diag(np.sqrt(self.prior_information))
        self._held = 0  # rows of the incomplete block, below R in the stack
        self._workspace = int(_dgeqrf_lwork(width + self.block_rows, width)[0])
        self.n_samples_seen_ = 0
        self._read: dict[str, np.ndarray] = {}  # what was read since the last update
        return self

    def update(self, regressor: np.ndarray, target: np.ndarray) -> BlockRecursiveLeastSquares:
        """One sample: ``regressor`` shape (n_parameters,), ``target`` shape (n_outputs,)."""
        self._check_row(regressor, target)
        return self._take(np.reshape(regressor, (1, -1)), np.reshape(target, (1, -1)))

    def update_many(self, regressors: np.ndarray,
                    targets: np.ndarray) -> BlockRecursiveLeastSquares:
        """The rows in order, shapes (n, n_parameters) and (n, n_outputs): the same numbers
        as ``update`` of each."""
        return self._take(*self._checked_rows(regressors, targets))

    def _take(self, regressors: np.ndarray, targets: np.ndarray) -> BlockRecursiveLeastSquares:
        n, width, stack = self.n_parameters, self.n_parameters + self.n_outputs, self._stack
        taken, count = 0, len(regressors)
        while taken < count:
            rows = min(self.block_rows - self._held, count - taken)
            into = slice(width + self._held, width + self._held + rows)
            stack[into, :n] = regressors[taken : taken + rows]
            stack[into, n:] = targets[taken : taken + rows]
            self._held += rows
            taken += rows
            if self._held == self.block_rows:
                self._absorb(stack)
                stack[:width] = np.triu(stack[:width])  # (below: Householder vectors)
                self._held = 0
        self.n_samples_seen_ += count
        self._read = {}
        return self

    def _absorb(self, stack: np.ndarray) -> None:
        """QR of ``stack`` ``[R; held rows]`` in place: its upper triangle becomes ``R``
        with the rows taken in (their weights applied first)."""
        width, lam = self.n_parameters + self.n_outputs, self.forgetting_factor
        if lam != 1.0:  # (the common case lam = 1 skips the weights)
            held = len(stack) - width
            stack[:width] *= lam ** (0.5 * held)
            stack[width:] *= (lam ** (0.5 * np.arange(held - 1, -1, -1.0)))[:, None]
        # (dgeqrf a, lwork, overwrite_a: in place)
        _, _, _, info = _dgeqrf(stack, self._workspace, 1)
        if info != 0:
            raise np.linalg.LinAlgError(f"dgeqrf: expected info 0; found {info}")

    def _factor(self) -> np.ndarray:
        """``R`` with the held rows taken in, shape (width, width), upper triangular
        (read-only); the stored factor unchanged."""
        width = self.n_parameters + self.n_outputs

        def absorb_held() -> np.ndarray:
            if self._held == 0:
                return self._stack[:width].copy()
            stack = np.array(self._stack[: width + self._held], order="F")
            self._absorb(stack)
            return np.triu(stack[:width])

        return self._read_only("factor", absorb_held)

    def _read_only(self, name: str, compute) -> np.ndarray:
        """``compute()`` once per update, kept read-only in ``_read`` until the next."""
        if name not in self._read:
            value = compute()
            value.flags.writeable = False
            self._read[name] = value
        return self._read[name]

    @property
    def coefficients_(self) -> np.ndarray:
        """``Theta = (R11^-1 R12)^T``, shape (n_outputs, n_parameters) (read-only)."""
        n = self.n_parameters

        def solve() -> np.ndarray:
            factor = self._factor()
            return _solve_triangular(factor[:n, :n], factor[:n, n:], check_finite=False).T

        return self._read_only("coefficients", solve)

    @property
    def sqrt_covariance_(self) -> np.ndarray:
        """``S = R11^-1``, shape (n_parameters, n_parameters), ``covariance_ = S S^T``
        (upper triangular, read-only)."""
        n = self.n_parameters
        return self._read_only("sqrt_covariance", lambda: _solve_triangular(
            self._factor()[:n, :n], np.eye(n), check_finite=False))

    @property
    def residual_cost_(self) -> np.ndarray:
        """``J = R22^T R22``, shape (n_outputs, n_outputs) (read-only)."""
        n = self.n_parameters
        return self._read_only("residual_cost", lambda: (
            self._factor()[n:, n:].T @ self._factor()[n:, n:]))

    @property
    def effective_samples_(self) -> float:
        """``sum_k lambda^(n-k)``; equals ``n_samples_seen_`` when ``lambda = 1``."""
        lam, count = self.forgetting_factor, self.n_samples_seen_
        return float(count) if lam == 1.0 else (1.0 - lam**count) / (1.0 - lam)

    @property
    def information_diagonal_(self) -> np.ndarray:
        """``diag(Phi W Phi^T)`` without the prior, shape (n_parameters,): excitation per
        regressor (0 for a regressor that was always zero: its column of ``R`` keeps the
        prior alone)."""
        root = self._factor()[: self.n_parameters, : self.n_parameters]
        return np.einsum("ij,ij->j", root, root) - self.prior_weight_

    @property
    def information_(self) -> np.ndarray:
        """``P^-1 = R11^T R11``, shape (n_parameters, n_parameters), the prior included."""
        root = self._factor()[: self.n_parameters, : self.n_parameters]
        return root.T @ root


def batch_least_squares(
    regressors: np.ndarray,
    targets: np.ndarray,
    *,
    forgetting_factor: float = 1.0,
    ridge: float | np.ndarray = 0.0,
) -> np.ndarray:
    """Weighted batch least squares, the reference :class:`RecursiveLeastSquares` must equal.

    Solves ``min sum_k lambda^(n-k) |y_k - Theta phi_k|^2 + lambda^n ridge |Theta|^2`` by a QR
    factorization of the weighted, ridge-augmented regressor matrix (no normal equations).

    Parameters
    ----------
    regressors : ndarray, shape (n_samples, n_parameters)
    targets : ndarray, shape (n_samples, n_outputs)
    forgetting_factor : float
        ``lambda`` in (0, 1].
    ridge : float or ndarray, shape (n_parameters,)
        ``delta >= 0``, the ridge ``lambda^n |diag(sqrt(delta)) Theta^T|^2``.

    Returns
    -------
    ndarray, shape (n_outputs, n_parameters)
        ``Theta``.
    """
    regressors = np.asarray(regressors, dtype=float)
    targets = np.asarray(targets, dtype=float)
    n_samples, n_parameters = regressors.shape
    weights = np.sqrt(forgetting_factor ** np.arange(n_samples - 1, -1, -1.0))
    ridge_root = np.sqrt(np.broadcast_to(ridge, (n_parameters,)) * forgetting_factor**n_samples)
    design = np.vstack([weights[:, None] * regressors, np.diag(ridge_root)])
    right = np.vstack([weights[:, None] * targets, np.zeros((n_parameters, targets.shape[1]))])
    solution, *_ = np.linalg.lstsq(design, right, rcond=None)
    return solution.T
