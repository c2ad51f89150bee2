# Modular policy (§4.1.1-4.1.2, fig. 6): PIN and AN, three hidden layers of decreasing width.
hidden: [64, 32, 16]
# one role's widths when they differ from `hidden` (null: `hidden`), e.g.
# policy.hidden_by_role.prey=[128,64,32] (ppgail.models.policy.role_hidden; docs/training.md)
hidden_by_role: {predator: null, prey: null}
sigma_min: 1.0e-3         # small constant added after softplus
# CPU cache block of the population-batched forward (bytes of activations per block;
# ~2 x L2). Ignored on CUDA (one block). See benchmarks/README.md "Policy forward".
block_bytes: 4194304
noise: per_neighbour     # per_neighbour (eq. 6-7, thesis) | pooled (one Gaussian after the attention pooling)
inputs: raw              # raw (eq. 2-4, thesis) | polar: log r and the unit bearing of each neighbour appended
                         # (ppgail.models.policy.polar_channels; docs/training.md)
squash: sigmoid          # sigmoid (eq. 7, thesis) | clip: clamp(0.5 + a / 4, 0, 1), reaches the turn limit
                         # (ppgail.models.policy.squash; docs/training.md)
