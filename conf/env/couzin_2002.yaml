# Couzin et al. (2002) in 2-D: unbounded space, speed 3, tau = 0.1 s, turn rate 40 deg/s.
# Used with expert=couzin_2002 (benchmarks/bench_couzin_states.py). width/height only place the
# start square (at the centre) and scale features; boundary none means no walls.
width: 200.0
height: 200.0
prey_speed: 3.0
pred_speed: 3.0
step_size: 0.1                  # tau
max_turn: 0.06981317007977318   # 40 deg/s * 0.1 s = 4 deg per step
max_speed: 3.0
boundary: none
