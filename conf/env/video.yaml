# Arena of the video expert (appendix C, table 5; appendix B: 10 px/frame, 99 % of turns within 18 deg).
width: 2160.0
height: 2160.0
prey_speed: 10.0
pred_speed: 10.0
step_size: 1.0
max_turn: 0.314
max_speed: 10.0
boundary: reflect
