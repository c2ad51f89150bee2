# Relative ES-step clipping: ||step|| <= alpha * ||theta|| (§4.5).
es_clip: {alpha: 0.05}
