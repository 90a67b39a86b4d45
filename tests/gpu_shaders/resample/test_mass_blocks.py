"""The pixel-mass pairs grouped into blocks of slices
(gpu_shaders/resample/mass_blocks_plan.py): every pair drawn once, in its own slice, and
every block's slices added back into the slab."""
import numpy as np
import pytest

from gpu_shaders.resample.mass_blocks_plan import (BLOCK_SLICES, SCRATCH_BYTES, SCRATCH_FRACTION,
                                    mass_blocks, union_reach, window_blocks, windows)


def random_pairs(rng, n_particles, layer_base, depth):
    """Each particle's run of slices (as the planner makes them), cut to the slab, in the
    slab's order: by slice, then particle."""
    first = rng.integers(layer_base - 5, layer_base + depth, n_particles)
    span = rng.integers(1, 15, n_particles)
    pairs = [(p, k) for p in range(n_particles) for k in range(first[p], first[p] + span[p])
             if layer_base <= k < layer_base + depth]
    pairs = np.array(sorted(pairs, key=lambda pk: (pk[1], pk[0])), np.float32)
    return pairs


def unpack(blocks):
    """The (particle, slice) pairs the blocks' masks name."""
    out = set()
    for p, b, mask in zip(blocks.particle, blocks.block, blocks.mask):
        for i in range(BLOCK_SLICES):
            if mask >> i & 1:
                out.add((int(p), blocks.layer_base + int(b) * BLOCK_SLICES + i))
    return out


@pytest.mark.parametrize("layer_base, depth", [(0, 40), (29, 13), (100, 5), (7, 6)])
def test_blocks_name_every_pair_once_and_nothing_else(layer_base, depth):
    rng = np.random.default_rng(depth)
    pairs = random_pairs(rng, 300, layer_base, depth)
    blocks = mass_blocks(pairs, layer_base)
    expected = {(int(p), int(k)) for p, k in pairs}
    assert unpack(blocks) == expected
    # one instance per (particle, block), sorted by block then particle
    keys = list(zip(blocks.block, blocks.particle))
    assert keys == sorted(set(keys))
    assert np.all((blocks.mask > 0) & (blocks.mask < 1 << BLOCK_SLICES))
    rows = blocks.rows(3)
    assert np.array_equal(rows[:, 0], blocks.particle)
    assert np.array_equal(rows[:, 1], layer_base + blocks.block * BLOCK_SLICES)
    assert np.array_equal(rows[:, 3], blocks.block % 3)


@pytest.mark.parametrize("depth", [1, 5, 6, 24, 40, 171, 2048])
@pytest.mark.parametrize("slice_bytes", [96 * 72 * 8, 1920 * 1080 * 8])
def test_the_scratch_window_is_a_quarter_of_the_slab_or_its_bytes_and_one_block_at_least(
        depth, slice_bytes):
    per_window = window_blocks(depth, slice_bytes)
    assert 1 <= per_window <= -(-depth // BLOCK_SLICES)
    slices = per_window * BLOCK_SLICES
    assert per_window == 1 or slices <= max(SCRATCH_FRACTION * depth,
                                            SCRATCH_BYTES / slice_bytes)
    # small images: the whole slab in one window (one clear, draw and add per slab)
    if slice_bytes * depth <= SCRATCH_BYTES:
        assert slices >= depth


@pytest.mark.parametrize("per_window, depth", [(1, 40), (3, 40), (7, 171), (2, 13)])
def test_windows_add_back_every_slice_their_blocks_draw_and_the_pixels_they_reach(
        per_window, depth):
    rng = np.random.default_rng(per_window + depth)
    n = 200
    pairs = random_pairs(rng, n, 0, depth)
    first = rng.integers(0, 90, (n, 2))
    boxes = np.hstack([first, rng.integers(1, 4, (n, 2))])   # first pixel, width, height
    stops = boxes[:, :2] + boxes[:, 2:]
    blocks = mass_blocks(pairs, 0)
    seen, added = 0, set()
    for (lo, hi), (first_layer, stop), block_boxes in windows(blocks, per_window, depth,
                                                              boxes):
        assert lo == seen   # the windows split the instances in order, none left out
        seen = hi
        in_window = blocks.block[lo:hi]
        assert len(set(in_window // per_window)) == 1   # one window's scratch layers
        first_block = first_layer // BLOCK_SLICES
        assert first_layer == first_block * BLOCK_SLICES == in_window.min() * BLOCK_SLICES
        assert stop == min((in_window.max() + 1) * BLOCK_SLICES, depth)
        assert len(block_boxes) == in_window.max() - first_block + 1
        for block, box in enumerate(block_boxes, first_block):
            mine = blocks.particle[lo:hi][in_window == block]
            if len(mine) == 0:
                assert not box.any()   # nothing to add: an empty quad
                continue
            # the box holds every particle's box, and is their union's bounds
            assert np.all(boxes[mine, :2] >= box[:2]) and np.all(stops[mine] <= box[2:])
            assert np.array_equal(box, np.r_[boxes[mine, :2].min(0), stops[mine].max(0)])
        added.update(range(first_layer, stop))
    assert seen == len(blocks.particle)
    assert {int(k) for k in pairs[:, 1]} <= added


@pytest.mark.parametrize("per_window, depth", [(3, 40), (7, 171)])
def test_one_add_per_window_covers_every_rules_blocks(per_window, depth):
    """Several rules' blocks share each window's scratch and its one add pass
    (union_reach): the layers cover every rule's, and each block's box is the union of
    the rules' boxes there (zeros where none has instances)."""
    rng = np.random.default_rng(depth)
    rules = []
    for n in (150, 60, 5):
        pairs = random_pairs(rng, n, 0, depth)
        boxes = np.hstack([rng.integers(0, 90, (n, 2)), rng.integers(1, 4, (n, 2))])
        rules.append(list(windows(mass_blocks(pairs, 0), per_window, depth, boxes)))
    by_window = {}
    for rule in rules:
        for _, layers, boxes in rule:
            by_window.setdefault(layers[0] // (BLOCK_SLICES * per_window), []).append(
                (layers, boxes))
    for reaches in by_window.values():
        (first, stop), union = union_reach(reaches)
        assert first == min(lo for (lo, _), _ in reaches)
        assert stop == max(hi for (_, hi), _ in reaches)
        for (lo, _), boxes in reaches:
            for block, box in enumerate(boxes, lo // BLOCK_SLICES - first // BLOCK_SLICES):
                if box.any():
                    assert np.all(union[block, :2] <= box[:2])
                    assert np.all(union[block, 2:] >= box[2:])
        # each union is the bounds of its blocks' boxes, nothing wider
        for block in range(len(union)):
            parts = [boxes[block - (lo // BLOCK_SLICES - first // BLOCK_SLICES)]
                     for (lo, _), boxes in reaches
                     if 0 <= block - (lo // BLOCK_SLICES - first // BLOCK_SLICES) < len(boxes)]
            parts = [b for b in parts if b.any()]
            if not parts:
                assert not union[block].any()
                continue
            parts = np.array(parts)
            assert np.array_equal(union[block], np.r_[parts[:, :2].min(0), parts[:, 2:].max(0)])
