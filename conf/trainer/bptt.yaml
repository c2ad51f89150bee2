# Differentiable rollouts through the arena (MGAIL-style, ppgail.train.bptt): reparameterised
# Gaussian turns, truncated BPTT, frozen critic score as reward. Refuses env.boundary=periodic.
name: bptt
label: bptt                # what run names call this option
worlds: 64
horizon: 30              # steps per world per iteration
bptt_steps: 10           # truncation length (10-30); one Adam step per chunk
lr: 1.0e-3
max_grad_norm: 1.0
bc_weight: 0.0
roles: null              # roles this trainer updates, e.g. [predator]; ES (the es group) updates the others. null: every role
stratify: {attack_share: null, fitness_share: null, critic_share: null, bc_share: '${bc.attack_share}', radius: 8.0}   # attack: predator within radius (arena units) of a prey
