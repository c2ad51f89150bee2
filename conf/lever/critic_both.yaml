# @package _global_
# The critic reads the embedding and the relational features.
lever_name: critic_both
critic:
  input: both
