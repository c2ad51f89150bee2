# Windows over contiguous frames; missing individuals are masked (removes the thesis' 1+32 limit).
mode: masked
length: 10                # T, thesis: 10
stride: 1
min_present: 0.8          # minimum fraction of the largest group present in every frame
split: recording          # recording | time
val_fraction: 0.2
