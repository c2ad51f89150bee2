# Start from the BC-pretrained policies (§4.5); trained on first use if paths.bc is missing.
bc_pretrain: {}
