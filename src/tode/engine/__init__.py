"""Training and evaluation on Lightning: config, LightningModule, DataModule, Trainer set-up,
non-learned fills, evaluation, reports, and the `tode demo` pipeline (docs/training.md,
docs/evaluation.md)."""
