# OpenCV background model + threshold + contour filtering: fast CPU default for clean top-down footage.
kind: threshold
roi: null                 # [x0, y0, x1, y1] rectangle, or [[x, y], ...] polygon, in pixels
