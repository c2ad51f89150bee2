# One critic on the concatenated predator and prey transition features (thesis §7 outlook).
mode: joint
