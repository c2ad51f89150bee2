# BC with per-role epochs (the default of expert=couzin_predator_prey): the lone predator's
# epochs cost about 1/30 of the 32 prey's, so it trains to convergence (early stopping,
# ~90 epochs, ~1.5 min); the prey stop at 30 epochs (~7 min on one core), still improving
# (the stage warns). With attack_share the prey learn the flee at epochs 15-30, at first at
# the school frames' cost; 80 epochs fit both kinds of frames better on four seeds, but their
# school moves away from the expert's and GAIL from them chased worse on the tuning seed
# (docs/results.md, session 17).
defaults:
  - default
max_epochs: {predator: 500, prey: 30}
# Half of the prey's loss on the frames with the predator within attack_radius (8, the Couzin
# flee zone; 11 % of the frames): with the plain MSE the prey turn away from a close predator
# on 42-51 % of the expert's frames (chance), with this on 80-92 % (expert 84-92 %), and the
# school's spacing and order come near the expert's (docs/results.md, session 14). The kept
# BC term of GAIL follows it (trainer.stratify.bc_share: ${bc.attack_share}).
attack_share: {prey: 0.5}
# The flee is a plateau, then a jump; at share 0.5 the jump came at epochs 7-26 on most seeds, after the
# cap on seeds 7, 21 and 25. From the first epoch until the prey's turn check first passes (at most 20
# epochs), 0.9 of their loss is on the attack frames: on six seeds, four of them held out, the jump came
# at epochs 4-7, and the school's frames fitted better at epoch 30 on three of the four held-out seeds
# (docs/results.md, session 24).
attack_warmup: {prey: 20}
# The prey's flee can arrive after the 30-epoch cap (seed 7 with polar rows: turning away on
# 49 % of the frames near the predator at epoch 33, 82 % at 36; docs/results.md, session 20):
# while the turn check fails, the prey train on, up to 30 more epochs. Where it passes at the
# stop the BC is the same as without; of four fresh seeds in session 21 it fired on one (seed
# 12: failed at epoch 30, passed at 40).
turn_wait: {prey: 30}
