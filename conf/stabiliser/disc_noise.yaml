# Gaussian noise on the critics' state inputs, linearly decayed to zero by half of training (§4.5).
disc_noise: {until_fraction: 0.5}
