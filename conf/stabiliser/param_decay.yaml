# Decay lr and sigma by train.gamma each generation (§4.5, Algorithm 1 line 15).
param_decay: {}
