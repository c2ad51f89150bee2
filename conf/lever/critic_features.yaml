# @package _global_
# The critic reads relational features (bearing, range, closing speed to the predator / nearest prey).
lever_name: critic_features
critic:
  input: features
