# Behavioural cloning pretraining (§4.5): MSE(expert action, mu), Adam, early stopping.
lr: 1.0e-3
batch_size: 64
max_epochs: 500
patience: 10
