# WGAN-GP critic on frozen-encoder transition features (§4.3, eq. 12-13), per role.
# Sign convention: the critic scores the expert higher; it minimises
# E[D(policy)] - E[D(expert)] + lambda_gp * GP (ppgail.models.critic.critic_loss).
hidden: [64, 32, 16]
prey: {lr: 5.0e-4, lambda_gp: 5.0, noise: 0.005, balance: 2}
predator: {lr: 2.0e-4, lambda_gp: 10.0, noise: 0.005, balance: 2}
batch_size: 64
max_gap: null          # critic balance: skip a critic step while its gap E[D(expert)]-E[D(policy)] exceeds this (null: never)
replay: {size: 0, share: 0.5, add: 64}   # past generations' policy windows in the critics' batches (ppgail.train.replay): size windows kept (0: off), share of each policy batch, windows taken per generation
input: embedding         # embedding (thesis) | features (relational: bearing, range, closing speed) | both | order (embedding + school order); or per role {predator: features, prey: embedding}
standardise: false       # true, or per role {predator: true}: fix each critic's input to the expert's per-channel mean/sd
                         # (train windows) and take the gradient penalty in those units (ppgail.models.critic.Critic)
standardise_windows: 512 # expert train windows (evenly spaced) the standardisation is measured on
school:                  # one critic of the whole prey school per frame (ppgail.train.school); weight 0 = off
  weight: 0.0            # its score (mean over a member's frames) x this is added to the ES fitness of `roles`
  roles: [prey]          # roles on ES that get it
  lr: 5.0e-4
  lambda_gp: 5.0
  balance: 2             # critic steps per generation
