# Critic score + lambda_avoid * prey distance to the predator + lambda_attack * (-predator distance
# to its nearest prey) (§5.4); distances in units of the arena diagonal.
mode: shaped
lambda_avoid: 0.1
lambda_attack: 0.1
