# Behavioural cloning pretraining (§4.5): MSE(expert action, deterministic policy output), Adam,
# early stopping on the validation split, best weights restored.
lr: 1.0e-3
batch_size: 64            # windows per step (all their present focal agents and frames)
max_epochs: 500           # or one per role, e.g. {predator: 500, prey: 30}: the lone predator's
                          # epochs cost ~1/30 of the 32 prey's, so it can train to convergence
patience: 10              # epochs without a better validation MSE (thesis §5.3)
turn_wait: 0              # epochs a role may train past its stop while its turn check fails (one
                          # predator only; ppgail.train.bc.fit_bc), e.g. {prey: 30}; 0 = stop as the thesis
attack_share: null        # share of the loss on attack frames (predator within attack_radius of the
                          # focal prey): one number or per role, e.g. {prey: 0.5}; null = plain MSE
attack_radius: 8.0        # arena units (the Couzin prey's flee zone)
attack_warmup: null       # epochs (at most; one number or per role, e.g. {prey: 20}) trained at
                          # attack_warmup_share from the first, until the role's turn check first
                          # passes, then at attack_share (one predator; ppgail.train.bc.fit_bc)
attack_warmup_share: 0.9  # the attack frames' share of the loss during that warmup
loss: mse                 # mse (thesis) | nll: minus the log-likelihood of the expert's action under the
                          # policy's own law (mean, noise, attention together; censored at the turn limit)
                          # | tobit: the same law with the noise fixed at train.start_scale (the mean only)
fit_noise: false          # true: after the MSE fit, fit the action noise (PIN's sigma row only) to the
                          # expert's actions by censored maximum likelihood (ppgail.train.bc_noise); the
                          # thesis fits the mean only and leaves the noise untrained
noise_frames: 20000       # focal frames of each split that noise fit uses
