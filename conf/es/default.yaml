# Mirrored-sampling ES (§4.1.3, eq. 9), per submodule (PIN, AN) and role.
num_perturbations: 64
prey: {lr: 5.0e-4, sigma: 0.1}
predator: {lr: 1.0e-4, sigma: 0.08}
rank_normalise: true
