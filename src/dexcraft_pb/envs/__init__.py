"""Environment wrappers: the TorchRL ``EnvBase`` over the core tasks."""
