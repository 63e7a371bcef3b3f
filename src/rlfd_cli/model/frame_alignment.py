"""What the time alignment compares when demonstrations were made on different layouts.

The DTW of :mod:`rlfd_cli.model.alignment` matches samples by their squared distance. On one
layout, world positions are right. On several, they are not: a gap that sits 20 mm further
along one layout's path makes the DTW match that layout's demonstrations to the template
where they are nearest in the plane, not where they pass the same gap. Three demonstrations
on each of the sample layouts v01, v03, v08, aligned on world positions, cross C up to 1.0 s
and D up to 0.8 s apart in canonical time (in their own times: 0.4 s and 0.8 s), so the
task-parameterised model sees a blurred phase at the gaps.

Each sample is compared instead in the frames of its own layout (:mod:`rlfd_cli.task.frames`),
each frame speaking near its origin. The features of a sample x are, for every frame p, its
position y_p = R_p^T (x - b_p) in the frame's unit axes (m), weighted by sqrt(w_p(x)):

    w_p(x) = exp(-r_p^2 / 2 L^2) / sum_q exp(-r_q^2 / 2 L^2),   r_p = |x - b_p| (m),

the responsibilities of isotropic Gaussians of sd L = RELEVANCE_M at the frame origins: a soft
assignment of the sample to its nearest frame. So near a gap its frame decides the match,
near A the start frame and near B the goal frame, and halfway between two the assignment
passes from one to the other over about L^2 / spacing. On one layout the plain fit's world
positions are kept (:func:`rlfd_cli.model.tpgmm.prepare_tp_fit`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from rlfd_cli.task.frames import TaskFrames

#: m: the sd of each frame's relevance around its origin. Measured on three sets of sample
#: layouts (v01/v03/v08, v02/v05/v07/v09, two-gaps/v04/v06; three simulated demonstrations
#: each; docs/method.md section 16): the canonical crossings of C and D within 0.04-0.17 s
#: and no extreme warp for 0.03-0.05 m; 0.2-0.5 s at 0.08 m; world positions 0.6-1.1 s. A
#: heavier-tailed relevance (1 / (1 + r^2 / L^2)) aligned the crossings as well but gave far
#: frames a say between the gaps and flagged 0-5 warps of each set as extreme.
RELEVANCE_M = 0.04


def frame_features(x: NDArray[np.float64], frames: TaskFrames,
                   relevance_m: float = RELEVANCE_M) -> NDArray[np.float64]:
    """Alignment features (N, 2P) of positions x (N, 2) m on the layout of ``frames``
    (module docstring): frame p's unit-axis coordinates (m) times sqrt(w_p(x))."""
    x = np.asarray(x, dtype=float)
    axes = frames.A / np.linalg.norm(frames.A, axis=1, keepdims=True)  # (P, 2, 2) unit columns
    y = np.einsum("pji,pnj->pni", axes, x[None] - frames.b[:, None])  # (P, N, 2)
    log_relevance = -(y ** 2).sum(axis=2) / (2.0 * relevance_m ** 2)  # (P, N)
    log_relevance -= log_relevance.max(axis=0, keepdims=True)
    relevance = np.exp(log_relevance)
    weight = relevance / relevance.sum(axis=0, keepdims=True)
    return np.concatenate(list(np.sqrt(weight)[:, :, None] * y), axis=1)
