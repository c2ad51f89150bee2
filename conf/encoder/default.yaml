# Transition encoder (§4.2.1) trained with VICReg (§4.2.2).
embed_dim: 32             # pooled neighbour embedding per agent
z_dim: 16                 # latent agent state z; transition features are 2z wide
hidden: 64                # hidden width of the attention / embedding / agent MLPs
projector: [64, 64]       # VICReg projector widths (hidden..., out); discarded after training
epochs: 100
batch_size: 64            # windows per step
lr: 1.0e-3
weights: {invariance: 25.0, variance: 25.0, covariance: 1.0}
variance_target: 1.0      # hinge on the per-dimension std of the projector output
augment: {state_noise: 0.02, neighbour_dropout: 0.10, feature_dropout: 0.05,
          protect_relations: false, protect_k: 1}   # true: never drop the predator row (prey) / k nearest prey (predator)
