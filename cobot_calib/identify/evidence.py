"""Prior strength from the data: the evidence (type-II maximum likelihood) of a Gaussian prior
around the start model (METHOD.md §5 "a prior", MacKay's evidence framework).

The DH deviations δ = x − x_start of one kind share one prior 1σ: the lengths (a_i, d_i), the
twists (α_i) and the joint offsets (θ_i); so do the joint compliances c_i of a compliant fit
(around the rigid robot, c = 0). For the linearised problem ``y = J δ + e``,
``e ~ N(0, s² I)``, ``δ_g ~ N(0, σ_g² I)``, the marginal likelihood ``p(y | σ)`` is stationary where

    σ_g² = |δ̂_g|² / γ_g,     γ_g = Σ_{i ∈ g} (1 − C_ii / σ_g²)

with δ̂ the MAP estimate and ``C`` its posterior covariance: ``γ_g`` counts the parameters of
group ``g`` that the data determine (0 … size of the group). Iterating MAP solve and this
update converges to the evidence maximum: a group the data determine well gets a wide prior
(σ_g ≫ its posterior σ: the MAP is the least-squares fit), a group they hardly see one as small
as its deviations support — the prior strength chosen by the training data alone, no folds.
"""
from __future__ import annotations

import numpy as np

#: the parameter kinds that share one prior 1σ (m for lengths, rad for twists and offsets,
#: rad/N·m for the joint compliances ``c<i>``, whose start is the rigid robot, 0)
GROUPS = {"a": "length", "d": "length", "alpha": "twist", "theta": "offset", "c": "compliance"}
#: bounds of a group's 1σ: below SIGMA_MIN the parameters are effectively held, above SIGMA_MAX
#: the prior is effectively flat (m or rad)
SIGMA_MIN, SIGMA_MAX = 1e-7, 1.0
#: the 1σ every group starts from (1 mm / 1 mrad: a manufacturing tolerance)
SIGMA_START = 1e-3


def prior_group(name: str) -> str | None:
    """The evidence group of a parameter name (``None``: no prior — base, tool points)."""
    return GROUPS.get(name.rstrip("0123456789"))


def update_sigmas(delta: np.ndarray, post_var: np.ndarray, sigma: np.ndarray, groups: np.ndarray) -> dict[str, float]:
    """One evidence update (module docstring): per group, ``σ_g² = |δ_g|² / γ_g``.

    ``delta``: MAP deviations from the start of the parameters with a prior; ``post_var``: their
    posterior variances (diagonal of ``C``); ``sigma``: the prior 1σ each had; ``groups``: the group
    of each. Returns group → new 1σ, clipped to [``SIGMA_MIN``, ``SIGMA_MAX``]."""
    delta, post_var, sigma = (np.asarray(v, float) for v in (delta, post_var, sigma))
    groups = np.asarray(groups)
    out = {}
    for g in dict.fromkeys(groups.tolist()):
        m = groups == g
        gamma = float(np.sum(1.0 - np.clip(post_var[m] / sigma[m] ** 2, 0.0, 1.0)))
        ss = float(np.sum(delta[m] ** 2))
        s = np.sqrt(ss / gamma) if gamma > 1e-9 else SIGMA_MIN
        out[g] = float(np.clip(s, SIGMA_MIN, SIGMA_MAX))
    return out

