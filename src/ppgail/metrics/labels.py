"""The one table of metric labels: ``{name: (title, y-label)}`` for every metric that a figure
plots (swarm metrics of §6.1, inter-group metrics, encoder-free distances).

``"{u}"`` in a y-label stands for the arena unit ("arena units" for Couzin experts, "px" for
video); :func:`metric_labels` fills it in, :func:`label` looks one metric up (an unknown name
is its own title and label).
"""

from __future__ import annotations

LABELS: dict[str, tuple[str, str]] = {
    # swarm metrics (ppgail.metrics.swarm, thesis §6.1)
    "polarization": ("Polarization", "polarization [0, 1]"),
    "milling": ("Milling (normalised angular momentum)", "milling [0, 1]"),
    "angular_momentum": ("Angular momentum", "|mean r × v̂| [{u}]"),
    "sparsity": ("Degree of sparsity", "mean dist. to centre [{u}]"),
    "predator_prey_distance": ("Mean predator-prey distance", "distance [{u}]"),
    "nearest_prey_distance": ("Predator → nearest prey", "distance [{u}]"),
    "escape_alignment": ("Escape alignment (all prey)", "cos(heading, away) [-1, 1]"),
    # inter-group metrics (ppgail.metrics.intergroup)
    "pursuit_alignment": ("Pursuit alignment", "cos(heading, to nearest prey) [-1, 1]"),
    "threatened_escape_alignment": ("Escape alignment (threatened prey)",
                                    "cos(heading, away) [-1, 1]"),
    "threatened_count": ("Threatened prey", "prey within the threat radius"),
    "contact": ("Contact", "fraction of worlds in contact [0, 1]"),
    "predator_turn_rate": ("Predator turn rate", "|turn| [deg / step]"),
    "prey_nn_distance": ("Prey nearest-neighbour distance", "distance [{u}]"),
    # encoder-free distances (ppgail.metrics.transition_features)
    "feat_sinkhorn": ("Feature Sinkhorn", "Sinkhorn divergence (standardised features)"),
    "feat_energy": ("Feature energy distance", "energy distance (standardised features)"),
}


def metric_labels(units: str = "arena units") -> dict[str, tuple[str, str]]:
    """Every label with ``{u}`` replaced by ``units``."""
    return {k: (t, y.format(u=units)) for k, (t, y) in LABELS.items()}


def label(name: str, units: str = "arena units") -> tuple[str, str]:
    """``(title, y-label)`` of ``name`` (``(name, name)`` when unknown)."""
    t, y = LABELS.get(name, (name, name))
    return t, y.format(u=units)
