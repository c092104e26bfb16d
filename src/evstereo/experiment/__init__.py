"""An experiment: its configuration, its checkpoints, the device it runs on, and a trained model
loaded back by path or by a shipped model's name. Built on the models, losses and data below it."""
