# ultralytics YOLO; weights from a local .pt (yours, or trained by ppgail.stages.detector_train).
kind: yolo
weights: ${paths.data}/detector/best.pt
model_yaml: yolo11n.yaml  # built offline when training from scratch
conf: 0.25
imgsz: 1088
roi: null
