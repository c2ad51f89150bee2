# EMA policies (ema-pytorch) collect the rollouts; started after 10 generations, updated every 5th (§4.5).
ema: {beta: 0.9, start: 10, every: 5}
