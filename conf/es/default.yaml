# Mirrored-sampling ES (§4.1.3, eq. 9), per submodule (PIN, AN) and role.
# These are the values of the embedded default (`python train.py`, <= 15 min on 2 CPU cores):
# few generations, so fewer perturbation pairs and a larger step than the thesis. The thesis
# values (appendix C tables 3-5: 64 pairs, lr 5e-4 / 2e-4 / 1e-4, sigma 0.1 / 0.08) are set by
# conf/experiment/thesis_*.yaml.
num_perturbations: 8
# prey lr 3e-2: on seeds 0 and 1 of the prey-only default it lowers both encoder-free held-out
# distances against 3e-3 (feature Sinkhorn 2.33-2.60 -> 1.68-1.75, feature energy 0.11-0.14 -> 0.02-0.03;
# docs/results.md "ES learning rate"); es_clip bounds the step (step norm 0.34-0.46 vs 0.15).
# It is also the prey lr of `expert=couzin_predator_prey`: there (ES from random, seed 0, 600 s)
# pursuit and escape stay at the random policies' level, as with 3e-3. The predator lr stays 3e-3.
prey: {lr: 3.0e-2, sigma: 0.1}
predator: {lr: 3.0e-3, sigma: 0.08}
rank_normalise: true      # centred ranks of the 2n fitnesses (Salimans et al. 2017)
