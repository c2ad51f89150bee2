# Mirrored-sampling ES (§4.1.3, eq. 9), per submodule (PIN, AN) and role.
# These are the values of the embedded default (`python train.py`, <= 15 min on 2 CPU cores):
# few generations, so fewer perturbation pairs and a larger step than the thesis. The thesis
# values (appendix C tables 3-5: 64 pairs, lr 5e-4 / 2e-4 / 1e-4, sigma 0.1 / 0.08) are set by
# conf/experiment/thesis_*.yaml.
num_perturbations: 8
prey: {lr: 3.0e-3, sigma: 0.1}
predator: {lr: 3.0e-3, sigma: 0.08}
rank_normalise: true      # centred ranks of the 2n fitnesses (Salimans et al. 2017)
