import pytest
from hil_harness import Chain


@pytest.fixture
def chain_factory(tmp_path):
    chains = []

    def make(model: str) -> Chain:
        c = Chain(tmp_path, model)
        chains.append(c)
        return c

    yield make
    for c in chains:
        c.stop_all()
