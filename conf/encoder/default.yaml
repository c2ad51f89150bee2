# Transition encoder (§4.2.1) trained with VICReg (§4.2.2).
embed_dim: 32
z_dim: 16
hidden: 64
projector: [64, 64]
epochs: 100
batch_size: 64
lr: 1.0e-3
weights: {invariance: 25.0, variance: 25.0, covariance: 1.0}
variance_target: 1.0      # hinge on the per-dimension std
augment: {state_noise: 0.02, neighbour_dropout: 0.10, feature_dropout: 0.05}
