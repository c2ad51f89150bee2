# The thesis rule (§3.2.1): exactly 1 predator and N prey present in every frame of the window.
mode: strict
length: 10
stride: 1
min_present: 1.0
split: recording
val_fraction: 0.2
