# One critic per role (the thesis design, §4.3).
mode: per_role
