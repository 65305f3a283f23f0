"""The flat tree every structure builds, the items it holds, and the one batched
traversal that answers every query over it."""
