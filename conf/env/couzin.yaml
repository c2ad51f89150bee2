# Arena of the Couzin experts (appendix C, tables 3-4).
width: 50.0
height: 50.0
prey_speed: 5.0
pred_speed: 5.0
step_size: 0.5
max_turn: 0.25          # rad per step; action 0/1 = -/+ max_turn
max_speed: 5.0          # velocity scale of the features (eq. 3)
boundary: reflect       # walls clamp the position and reflect the heading (§4.4)
