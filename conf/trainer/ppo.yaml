# GAIL with per-agent rewards and clipped PPO (ppgail.train.ppo, TorchRL ClipPPOLoss + GAE).
# Every agent's reward is the critic score of its own transition. docs/trainers.md
name: ppo
label: ppo                # what run names call this option
worlds: 64               # parallel arena worlds per iteration
horizon: 32              # steps per world per iteration (truncated, bootstrapped by GAE)
world_steps: null        # a multiple of horizon: worlds live on across iterations for up to this many steps; null = restart every iteration
epochs: 4                # PPO epochs over each batch
minibatch: 2048          # transitions per Adam step; or per role {predator: a, prey: b}
max_transitions: null    # per iteration and role, a random subset the epochs use (after GAE on all), e.g. {prey: 8192}; null = all
target_kl: null          # per role: a role's epochs stop before the step whose approx. KL exceeds 1.5 x this (SB3/cleanrl), e.g. {prey: 0.02}; null = never
clip: 0.2                # PPO ratio clip epsilon
gamma: 0.99
lmbda: 0.95              # GAE lambda
lr: 3.0e-4               # Adam, policy and value net of a role together; or per role {predator: a, prey: b}
entropy_coef: 0.0        # entropy bonus; or per role {predator: a, prey: b}
anchor_kl: 0.0           # per role: weight of KL(pi || the starting policy) on the minibatch's states, e.g. {prey: 1.0}
value_coef: 0.5
value_hidden: [32, 32]   # value net: attention-pooled neighbour embedding [0], head [1:]
max_grad_norm: 0.5
normalize_advantage: true
bc_weight: 0.0           # > 0: BC loss on expert windows kept during training
roles: null              # roles this trainer updates, e.g. [predator]; ES (the es group) updates the others. null: every role
stratify: {attack_share: null, fitness_share: null, critic_share: null, bc_share: '${bc.attack_share}', radius: 8.0}   # attack: predator within radius (arena units) of a prey
