"""Multiplicative model noise of the paper's Eq. 17: ``m_hat = m (1 + alpha r)``, ``r ~ U[-1, 1]``
(``docs/design.md``, "Model noise (Eq. 17)")."""

from __future__ import annotations

import numpy as np


def perturb_model(M: np.ndarray, C: np.ndarray, G: np.ndarray, noise_level: float,
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Noisy copies of ``M`` (..., 3, 3), ``C`` (..., 3, 3) and ``G`` (..., 3).

    Every element gets its own draw ``r ~ U[-1, 1]``; ``noise_level`` is ``alpha`` (0 to 1).
    With ``noise_level == 0`` the model is returned unchanged (copies) and no draw is made.
    """
    if noise_level == 0.0:
        return M.copy(), C.copy(), G.copy()
    lead = G.shape[:-1]
    r = rng.uniform(-1.0, 1.0, size=(*lead, 21))
    scale = 1.0 + noise_level * r
    return (M * scale[..., 0:9].reshape((*lead, 3, 3)), C * scale[..., 9:18].reshape((*lead, 3, 3)),
            G * scale[..., 18:21])
