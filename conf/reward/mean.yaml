# The critic score, averaged over transitions and agents (table 3 `update_mode: mean`).
mode: mean
lambda_avoid: 0.0
lambda_attack: 0.0
