"""admbench's test suite (a package, so ``tests.helpers`` imports the same way from every test module,
from pytest and from scripts such as the torchrun worker ``python -m tests.helpers.ddp_worker``)."""
