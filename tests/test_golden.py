"""Every buffer and visibility is bit-identical to the stored digests (tests/golden.py)."""
import json

import pytest

from golden import DIGESTS, compute_digests


@pytest.mark.slow
def test_buffers_and_visibility_match_stored_digests():
    stored = json.loads(DIGESTS.read_text())
    now = compute_digests()
    changed = [f"{scene}:{key}" for scene in stored for key in stored[scene]
               if now.get(scene, {}).get(key) != stored[scene][key]]
    assert set(now) == set(stored)
    assert not changed, f"{len(changed)} buffers changed: {', '.join(changed[:12])}"
