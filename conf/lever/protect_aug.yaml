# @package _global_
# VICReg augmentation never drops the predator row of a prey nor the nearest-prey row of the predator.
lever_name: protect_aug
encoder:
  augment: {protect_relations: true}
