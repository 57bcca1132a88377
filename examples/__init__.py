"""Examples of controllers of your own: ``dob evaluate --agent examples.my_controller:PDCorrection --trust``."""
