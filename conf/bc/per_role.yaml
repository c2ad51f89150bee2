# BC with per-role epochs (the default of expert=couzin_predator_prey): the lone predator's
# epochs cost about 1/30 of the 32 prey's, so it trains to convergence (early stopping,
# ~90 epochs, ~1.5 min); the prey stop at 30 epochs (~7 min on one core), where their
# validation MSE still falls by ~0.1 % per epoch (docs/results.md "The chase").
defaults:
  - default
max_epochs: {predator: 500, prey: 30}
