r"""Lower bounds on the inter-event steps and times (paper, Section IV: Theorems 3-4, Corollary 4).

With the exact discretisation :math:`E = e^{Sh}`, :math:`\Phi = \int_0^h e^{S\tau}d\tau` and the
effective leader-following matrix :math:`H_d` (:math:`H`, or :math:`DH` for the modified
observer (25) of Corollary 3), the error dynamics (10) are
:math:`\tilde\eta(t_{k+1}) = F\tilde\eta(t_k) + G\bar\eta(t_k)` with

.. math::
    F(\mu) = I_N\otimes E - \mu H_d\otimes\Phi, \qquad G(\mu) = \mu H_d\otimes\Phi .

The section's constants are :math:`\gamma = \rho(F)`, :math:`\beta = \sup_{k\ge0}
\|F^k\|_2/\gamma^k` (so :math:`\|F^k\|\le\beta\gamma^k`), and, for triggers inside the
exponential envelope (30)
:math:`\sigma_m e^{-\alpha t}\le f_i(t)\le\sigma_M e^{-\alpha t}`,

.. math::
    \chi_1 = \mu\|H_d\|\sqrt N\sigma_M,\qquad
    \chi_2(h) = \frac{\chi_1\beta\|G\|e^{\alpha h}}{1 - x},\qquad
    \chi_3(k,h) = \mu\|H_d\|\beta\|\tilde\eta(t_0)\|x^k + \chi_2(h)(1 - x^k),
    \qquad x = \gamma e^{\alpha h}.

**Theorem 3**: every inter-event step :math:`s^i_l = k - k^i_l` of follower
:math:`i`, where :math:`k` is the step of the event that *ends* the interval, satisfies
:math:`s^i_l > s(k,h)`, the unique :math:`s\ge0` with

.. math::
    \frac{e^{\|S\|sh} - 1}{\|S\|} = \frac{\sigma_m}{\gamma^{-s}\chi_3(k,h) + \chi_1 e^{\alpha hs}}
    \qquad(\text{left side } = sh \text{ when } \|S\| = 0),

and :math:`s(k,h)\to s^*(h)` (same equation with :math:`\chi_2` for :math:`\chi_3`) when
:math:`x<1`, :math:`s(k,h)\to0` when :math:`x\ge1`.
**Corollary 4**: when :math:`\|e^{St}\| = 1` (:math:`S = 0` or :math:`S^T = -S`) the
left side is :math:`sh`. **Theorem 4**: :math:`\tau_d(k,h)` and :math:`\tau_d^*(h)`
solve the same equations in :math:`\tau = sh`, hence :math:`\tau_d(k,h) = h\,s(k,h)` and
:math:`\tau_d^*(h) = h\,s^*(h)` exactly.

The proof needs :math:`0<\gamma<1` and :math:`\beta<\infty`; it holds for :math:`\alpha = 0` too.
See ``docs/bounds.md`` for the numerics and the check of the paper's Example 3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from etswarm.protocol.discretize import zoh
from etswarm.protocol.errors import SpecError
from etswarm.protocol.problem import Problem
from etswarm.protocol.theory.logmath import log_expm1_over
from etswarm.protocol.theory.structured import structured_constants
from etswarm.protocol.theory.transient import TransientConstant, transient_constant
from etswarm.protocol.triggers import ExponentialEnvelope
from etswarm.protocol.validate import as_matrix

__all__ = ["InterEventBound", "theorem3_bound", "beta_certified"]

_SKEW_RTOL = 1e-12          # ||S + S^T|| <= _SKEW_RTOL ||S||  ->  Corollary 4 applies


# --------------------------------------------------------------------------------------------
# Theorems 3 and 4, Corollary 4
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class InterEventBound:
    r"""The bounds :math:`s(k,h)`, :math:`s^*(h)` of Theorem 3 / Corollary 4 and
    :math:`\tau_d = h s`, :math:`\tau_d^* = h s^*` of Theorem 4.

    Fields are the section's constants: ``norm_G`` :math:`=\|G\|_2`, ``norm_H``
    :math:`=\|H_d\|_2`, ``norm_S`` :math:`=\|S\|_2`, ``chi1``, ``chi2`` (:math:`+\infty` when
    :math:`x = 1`, negative when :math:`x>1`), the envelope ``sigma_m``, ``sigma_M``, ``alpha``,
    the sampling period ``h``, gain ``mu``, followers ``N``, ``eta_tilde0_norm``
    :math:`=\|\tilde\eta(t_0)\|`, and ``skew``: use Corollary 4's left side :math:`sh` (valid when
    :math:`\|e^{St}\|\le1`). ``valid_until`` is the envelope's validity horizon (time).

    Build it with :meth:`from_system`. ``applicable`` is False (and ``reason`` says why) when
    :math:`\beta = \infty` or :math:`\gamma\notin(0,1)`; then :meth:`s` is 0 (vacuous bound) and
    :attr:`s_star` is ``None``.
    """

    gamma: float
    beta: float
    norm_G: float  # noqa: N815 (the paper's ||G||)
    norm_H: float  # noqa: N815
    norm_S: float  # noqa: N815
    chi1: float
    chi2: float
    sigma_m: float
    sigma_M: float  # noqa: N815 (the paper's sigma_M)
    alpha: float
    h: float
    mu: float
    N: int
    eta_tilde0_norm: float
    skew: bool
    valid_until: float = math.inf
    beta_info: TransientConstant | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("sigma_m", "sigma_M", "h", "mu"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise SpecError(f"must be a finite number > 0, got {v!r}", field=name)
        for name in ("alpha", "eta_tilde0_norm", "norm_G", "norm_H", "norm_S", "gamma"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise SpecError(f"must be a finite number >= 0, got {v!r}", field=name)
        if not (self.beta > 0):
            raise SpecError(f"must be > 0 (may be inf), got {self.beta!r}", field="beta")
        chi1 = self.mu * self.norm_H * math.sqrt(self.N) * self.sigma_M
        if not math.isclose(self.chi1, chi1, rel_tol=1e-9):
            raise SpecError(f"is {self.chi1!r} but mu ||Hd|| sqrt(N) sigma_M = {chi1!r}",
                            field="chi1")

    # ---- derived constants -----------------------------------------------------------------
    @property
    def log_x(self) -> float:
        r""":math:`\ln x = \ln\gamma + \alpha h` (``-inf`` when :math:`\gamma = 0`)."""
        return math.log(self.gamma) + self.alpha * self.h if self.gamma > 0 else -math.inf

    def __repr__(self) -> str:
        head = f"InterEventBound(h={self.h:g}, mu={self.mu:g}, N={self.N}, "
        if not self.applicable:
            return head + f"gamma={self.gamma:.6g}, beta={self.beta:.6g}, not applicable)"
        s = "none" if self.s_star is None else f"{self.s_star:.6g}"
        return head + f"gamma={self.gamma:.6g}, beta={self.beta:.6g}, s_star={s})"

    @property
    def x(self) -> float:
        r""":math:`x = \gamma e^{\alpha h}`; Theorem 3's cases are :math:`x<1`, :math:`x\ge1`."""
        return self.gamma * math.exp(self.alpha * self.h)

    @property
    def applicable(self) -> bool:
        """True iff the theorem's hypotheses on (beta, gamma) hold: beta finite, 0 < gamma < 1."""
        return math.isfinite(self.beta) and 0.0 < self.gamma < 1.0

    @property
    def reason(self) -> str:
        """Why the bound is (not) applicable."""
        if self.gamma >= 1.0:
            return (f"gamma = rho(F) = {self.gamma:.6g} >= 1: F is not Schur, Theorem 3 does "
                    "not apply (s = 0)")
        if self.gamma == 0.0:
            return ("gamma = 0 (nilpotent F): pass beta=transient_constant(F, gamma=g) with "
                    "0 < g < 1")
        if not math.isfinite(self.beta):
            why = self.beta_info.method if self.beta_info is not None else "beta = inf"
            return f"beta is infinite ({why}): the bound is vacuous (s = 0)"
        return "0 < gamma < 1 and beta < inf: Theorem 3 applies"

    @property
    def _c(self) -> float:
        r""":math:`c = \chi_1\beta\|G\|e^{\alpha h}`, so :math:`\chi_2 = c/(1-x)`."""
        return self.chi1 * self.beta * self.norm_G * math.exp(self.alpha * self.h)

    @property
    def _a(self) -> float:
        r""":math:`a = \mu\|H_d\|\beta\|\tilde\eta(t_0)\|`, the coefficient of :math:`x^k`."""
        return self.mu * self.norm_H * self.beta * self.eta_tilde0_norm

    # ---- chi3 --------------------------------------------------------------------------------
    @staticmethod
    def _as_steps(k: Any) -> np.ndarray:
        karr = np.asarray(k, dtype=float)
        if not np.all(np.isfinite(karr)) or np.any(karr < 0):
            raise SpecError("steps k must be finite and >= 0", field="k")
        return karr

    def _log_chi3(self, k: np.ndarray) -> np.ndarray:
        r""":math:`\ln\chi_3(k,h)` with :math:`\chi_3 = a x^k + c\,q_k`,
        :math:`q_k = (1-x^k)/(1-x) = \sum_{j<k}x^j` (:math:`= k` at :math:`x = 1`), formed in logs
        so that it never overflows."""
        a, c, L = self._a, self._c, self.log_x
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            if L > 0:
                # chi3 = x^k (a + c (1 - x^-k)/(x - 1))
                q = -np.expm1(-k * L) / math.expm1(L)
                return k * L + np.log(a + c * q)
            if L == 0:
                return np.log(a + c * k)
            if math.isinf(L):                       # gamma = 0: x^k = [k == 0]
                xk = np.where(k == 0, 1.0, 0.0)
                q = np.where(k == 0, 0.0, 1.0)
            else:
                xk = np.exp(k * L)
                q = np.expm1(k * L) / math.expm1(L)
            return np.log(a * xk + c * q)

    def chi3(self, k: Any) -> np.ndarray:
        r""":math:`\chi_3(k,h)` elementwise (``inf`` only when it exceeds the float range)."""
        karr = self._as_steps(k)
        with np.errstate(over="ignore"):
            return np.exp(self._log_chi3(karr))

    # ---- the root solve ------------------------------------------------------------------------
    def _residual(self, u: np.ndarray, log_c3: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r"""``r(u) = ln(lhs(s) * denominator(s)) - ln sigma_m`` at :math:`s = e^u`, and dr/du."""
        s = np.exp(u)
        lg = math.log(self.gamma)
        ah = self.alpha * self.h
        if self.skew or self.norm_S == 0.0:
            log_psi = u + math.log(self.h)
            dpsi = np.ones_like(u)
        else:
            z = self.norm_S * self.h * s
            log_psi = u + math.log(self.h) + log_expm1_over(z)
            with np.errstate(divide="ignore", invalid="ignore"):
                dpsi = np.where(z > 1e-300, z / -np.expm1(-np.maximum(z, 1e-300)), 1.0)
        a1 = -s * lg + log_c3
        a2 = math.log(self.chi1) + ah * s
        log_D = np.logaddexp(a1, a2)
        r = log_psi + log_D - math.log(self.sigma_m)
        with np.errstate(invalid="ignore"):
            w3 = np.where(np.isneginf(a1), 0.0, np.exp(a1 - log_D))
            w1 = np.exp(a2 - log_D)
        dr = dpsi + s * (w3 * (-lg) + w1 * ah)
        return r, dr

    def _solve(self, log_c3: np.ndarray) -> np.ndarray:
        r"""Solve ``r(u) = 0`` elementwise; return :math:`s = e^u`.

        Bracket (proved): :math:`s_{hi} = \sigma_m/(h(\chi_1+\chi_3))` has :math:`r\ge0` because
        the left side is :math:`\ge sh` and the denominator :math:`\ge\chi_1+\chi_3`;
        :math:`s_{lo} = s_{hi}e^{-r(s_{hi})}` has :math:`r\le0` because the left side is convex
        with value 0 at 0 (so :math:`\le s\,\mathrm{lhs}(s_{hi})/s_{hi}` on
        :math:`[0,s_{hi}]`) and the denominator is increasing. Newton steps in
        :math:`u = \ln s`, replaced by bisection whenever they leave the bracket.
        """
        u_hi = (math.log(self.sigma_m) - math.log(self.h)
                - np.logaddexp(math.log(self.chi1), log_c3))
        r_hi, _ = self._residual(u_hi, log_c3)
        u_lo = u_hi - r_hi
        u = u_lo.copy()
        for _ in range(200):
            r, dr = self._residual(u, log_c3)
            u_hi = np.where(r >= 0, u, u_hi)
            u_lo = np.where(r <= 0, u, u_lo)
            u_new = u - r / dr
            out = ~((u_new > u_lo) & (u_new < u_hi))
            u_new = np.where(out, 0.5 * (u_lo + u_hi), u_new)
            tol = 1e-15 * np.maximum(1.0, np.abs(u))
            done = (np.abs(u_new - u) <= tol) | (u_hi - u_lo <= tol) | (r == 0)
            u = np.where(r == 0, u, u_new)
            if np.all(done):
                break
        return np.exp(u)

    def s(self, k: Any) -> np.ndarray:
        r"""Theorem 3's :math:`s(k,h)` (Corollary 4's when ``skew``), elementwise in ``k``.

        Vectorised safeguarded Newton/bisection in :math:`\ln s` on the proved bracket of
        :meth:`_solve`, to about 1e-15 relative. Zero when the bound is not ``applicable``.
        """
        karr = self._as_steps(k)
        if not self.applicable:
            return np.zeros(karr.shape)
        return self._solve(np.atleast_1d(self._log_chi3(karr))).reshape(karr.shape)

    @cached_property
    def s_star(self) -> float | None:
        r""":math:`s^*(h)` of Theorem 3 (eq. (34b)): :math:`\chi_3\to\chi_2`; ``None`` when
        :math:`x\ge1` (then :math:`s(k,h)\to0`) or when the bound is not applicable."""
        if not self.applicable or self.log_x >= 0:
            return None
        log_c2 = math.log(self._c) - math.log(-math.expm1(self.log_x))
        return float(self._solve(np.array([log_c2]))[0])

    @property
    def s_limit(self) -> float:
        r""":math:`\lim_{k\to\infty}s(k,h)`: :math:`s^*(h)` if :math:`x<1`, else 0."""
        return self.s_star if self.s_star is not None else 0.0

    def tau_d(self, k: Any) -> np.ndarray:
        r"""Theorem 4's :math:`\tau_d(k,h) = h\,s(k,h)` (the equations coincide under
        :math:`\tau = sh`)."""
        return self.h * self.s(k)

    @property
    def tau_d_star(self) -> float | None:
        r"""Theorem 4's :math:`\tau_d^*(h) = h\,s^*(h)`, or ``None`` when :math:`s^*` is."""
        return None if self.s_star is None else self.h * self.s_star

    # ---- construction -------------------------------------------------------------------------
    def with_envelope(self, S: np.ndarray, envelope: ExponentialEnvelope,
                      eta_tilde0_norm: float) -> InterEventBound:
        r"""The bound of the same :math:`(S, H_d, h, \mu)` for other triggers (another envelope
        (30)) or another :math:`\|\tilde\eta(t_0)\|`: :math:`\beta`, :math:`\gamma`,
        :math:`\|H_d\|` and :math:`\|G\|` depend on :math:`h`, :math:`\mu` and the graph only,
        so they are kept and only :math:`\chi_1`, :math:`\chi_2` are formed again (the same
        numbers :func:`theorem3_bound` gives for that problem, Corollary 4 chosen as its
        default does). ``S`` is the leader matrix this bound was built for."""
        if self.beta_info is None:
            raise SpecError("this bound was built from bare constants; build it with "
                            "from_system or theorem3_bound", field="beta_info")
        return self._from_constants(np.asarray(S, dtype=float), self.N, self.h, self.mu,
                                    envelope, eta_tilde0_norm, self.beta_info, self.norm_H,
                                    self.norm_G, corollary4=None)

    @classmethod
    def from_system(cls, S: np.ndarray, Hd: np.ndarray, h: float, mu: float,
                    envelope: ExponentialEnvelope, eta_tilde0_norm: float,
                    beta: TransientConstant | None = None, *,
                    corollary4: bool | None = None,
                    beta_max_steps: int | None = None) -> InterEventBound:
        r"""Build the bound from ``S``, the effective ``Hd``, ``h``, ``mu``: dense
        :math:`F, G` (``np.kron``, exact ZOH), :math:`\beta,\gamma` from
        :func:`transient_constant` unless ``beta`` is given; ``beta_max_steps`` caps its scan
        (``method`` then says ``CAP``: a lower bound of the sup). ``corollary4``: ``None`` uses
        Corollary 4 iff :math:`\|S+S^T\|\le10^{-12}\|S\|`; ``False`` always Theorem 3's
        :math:`(e^{\|S\|sh}-1)/\|S\|`; ``True`` forces :math:`sh` (valid iff
        :math:`\lambda_{max}(S+S^T)\le0`, checked to :math:`10^{-12}\|S\|`, else ``SpecError``).
        """
        S = as_matrix(S, name="S", square=True)
        Hd = as_matrix(Hd, name="Hd", square=True)
        for name, v in (("h", h), ("mu", mu)):
            if not (math.isfinite(v) and v > 0):
                raise SpecError(f"must be a finite number > 0, got {v!r}", field=name)
        N = Hd.shape[0]
        E, Phi = zoh(S, h)
        G = mu * np.kron(Hd, Phi)
        F = np.kron(np.eye(N), E) - G
        return cls._assemble(S, Hd, F, G, h, mu, envelope, eta_tilde0_norm, beta,
                             corollary4=corollary4, beta_max_steps=beta_max_steps)

    @classmethod
    def _assemble(cls, S: np.ndarray, Hd: np.ndarray, F: np.ndarray, G: np.ndarray, h: float,
                  mu: float, envelope: ExponentialEnvelope, eta_tilde0_norm: float,
                  beta: TransientConstant | None, *, corollary4: bool | None,
                  beta_max_steps: int | None) -> InterEventBound:
        """The section's constants from the matrices of eq. (10) (shared by both builders)."""
        _check_inputs(envelope, eta_tilde0_norm)
        rho = float(np.max(np.abs(np.linalg.eigvals(F))))
        if beta is None:
            if rho >= 1:  # F is not Schur: Theorem 3 does not apply, no need to scan for beta
                beta = TransientConstant(math.inf, rho, f"not computed: gamma = rho(F) = {rho!r} "
                                         ">= 1 (F is not Schur)", 0, False, None)
            else:
                beta = transient_constant(F, k_max=beta_max_steps)
        elif beta.gamma < rho * (1 - 1e-9) and math.isfinite(beta.value):
            raise SpecError(f"gamma = {beta.gamma!r} < rho(F) = {rho!r}: this beta was "
                            "computed for another F", field="beta")
        return cls._from_constants(S, Hd.shape[0], h, mu, envelope, eta_tilde0_norm, beta,
                                   float(np.linalg.norm(Hd, 2)), float(np.linalg.norm(G, 2)),
                                   corollary4=corollary4)

    @classmethod
    def _from_constants(cls, S: np.ndarray, N: int, h: float, mu: float,
                        envelope: ExponentialEnvelope, eta_tilde0_norm: float,
                        beta: TransientConstant, norm_H: float, norm_G: float, *,  # noqa: N803
                        corollary4: bool | None) -> InterEventBound:
        r"""The bound from :math:`\beta,\gamma` (``beta``), :math:`\|H_d\|`, :math:`\|G\|`
        however they were obtained (dense here, structured in :mod:`.structured`)."""
        _check_inputs(envelope, eta_tilde0_norm)
        norm_S = float(np.linalg.norm(S, 2))
        sym = S + S.T
        if corollary4 is None:
            skew = float(np.linalg.norm(sym, 2)) <= _SKEW_RTOL * norm_S
        elif corollary4:
            lmax = float(np.linalg.eigvalsh(sym).max())
            if lmax > _SKEW_RTOL * norm_S:
                raise SpecError(f"Corollary 4 needs ||e^(St)|| <= 1, i.e. S + S^T <= 0, but "
                                f"lambda_max(S + S^T) = {lmax:.3g}", field="corollary4")
            skew = True
        else:
            skew = False
        sigma_M = float(envelope.sigma_M)
        chi1 = mu * norm_H * math.sqrt(N) * sigma_M
        g = float(beta.gamma)
        if g > 0 and math.isfinite(beta.value):
            L = math.log(g) + envelope.alpha * h
            c = chi1 * beta.value * norm_G * math.exp(envelope.alpha * h)
            chi2 = c / -math.expm1(L) if L != 0 else math.inf
        else:
            chi2 = math.inf
        return cls(gamma=g, beta=float(beta.value), norm_G=norm_G, norm_H=norm_H,
                   norm_S=norm_S, chi1=chi1, chi2=chi2, sigma_m=float(envelope.sigma_m),
                   sigma_M=sigma_M, alpha=float(envelope.alpha), h=float(h), mu=float(mu),
                   N=N, eta_tilde0_norm=float(eta_tilde0_norm), skew=bool(skew),
                   valid_until=float(envelope.valid_until), beta_info=beta)


def _check_inputs(envelope: ExponentialEnvelope, eta_tilde0_norm: float) -> None:
    if not (math.isfinite(eta_tilde0_norm) and eta_tilde0_norm >= 0):
        raise SpecError(f"must be a finite number >= 0, got {eta_tilde0_norm!r}",
                        field="eta_tilde0_norm")
    if not (envelope.sigma_m > 0 and envelope.sigma_M >= envelope.sigma_m
            and envelope.alpha >= 0):
        raise SpecError("needs 0 < sigma_m <= sigma_M and alpha >= 0, got "
                        f"{envelope!r}", field="envelope")


def theorem3_bound(problem: Problem, *, beta_max_steps: int | None = None,
                   corollary4: bool | None = None) -> InterEventBound | None:
    r"""Theorem 3's bound for a run: its :math:`F`, :math:`G`, :math:`H_d` and envelope (30).

    ``None`` when the triggers have no exponential envelope (``periodic``: :math:`f_i` is not
    positive, Theorems 3-4 do not apply). ``beta_max_steps`` caps the scan for :math:`\beta`
    (a number of powers, so the result is the same on every machine; default
    :func:`~etswarm.protocol.theory.transient.default_scan_steps`). A large graph
    (``problem.structured``) takes the structured path of :mod:`.structured` (no dense F).
    """
    env = problem.envelope
    if env is None:
        return None
    if problem.structured:
        c = structured_constants(problem.spectra, problem.Hd_sparse, problem.E, problem.Phi,
                                 problem.mu)
        return InterEventBound._from_constants(problem.S, problem.N, problem.h, problem.mu, env,
                                               problem.eta_tilde0_norm, c.beta, c.norm_H,
                                               c.norm_G, corollary4=corollary4)
    return InterEventBound._assemble(problem.S, problem.Hd, problem.F, problem.G, problem.h,
                                     problem.mu, env, problem.eta_tilde0_norm, None,
                                     corollary4=corollary4, beta_max_steps=beta_max_steps)


def beta_certified(bound: InterEventBound) -> bool:
    """``True`` when beta is the converged sup (not cut by a cap) or equals its rigorous bound."""
    info = bound.beta_info
    if info is None or not math.isfinite(bound.beta):
        return False
    return "CAP" not in info.method or (info.upper is not None and info.upper <= info.value)
