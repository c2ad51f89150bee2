# Per-role trainers: PPO for the predator, ES (the es group) for the prey (trainer.roles,
# docs/trainers.md "Per-role trainers"). Every other setting is trainer/ppo.yaml's.
defaults:
  - ppo
  - _self_
roles: [predator]
label: ppo_predator
