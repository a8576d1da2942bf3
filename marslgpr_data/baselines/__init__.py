"""The paper's displacement baselines, as example consumers of the dataset API.

Each model lives in its own subpackage (its config, its ``nn.Module``, its training); the
wheel-encoder rows need no model. They use only the public API (``SequenceDataset``, the
DataModule, the filters), as a user's own model would, and write predictions files that the
metrics read without torch.
"""
