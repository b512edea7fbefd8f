"""The MP4 writer: H.264/yuv420p that reads back frame for frame, written atomically."""

import av
import numpy as np
import pytest

from physrig import OutputPathError
from render import Mp4Writer


@pytest.fixture(scope="module")
def rendered_frames(default_rig):
    """Twelve real frames: the default head opening its jaw, rendered by physrig."""
    from render import FaceRenderer, RenderOptions

    k = default_rig.index("jawOpen")
    frames = []
    with FaceRenderer(default_rig.neutral, default_rig.faces, default_rig.face_part, default_rig.part_names,
                      RenderOptions(320, 240)) as r:
        for i in range(12):
            a = np.zeros(len(default_rig.names))
            a[k] = i / 11
            frames.append(r.render(default_rig.evaluate(a)).color)
    return frames


def read_back(path):
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        meta = (s.codec_context.name, s.codec_context.pix_fmt, s.average_rate)
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    return meta, frames


def test_mp4_reads_back_frame_for_frame(rendered_frames, tmp_path):
    path = tmp_path / "clip.mp4"
    with Mp4Writer(path, 24, 320, 240) as w:
        for f in rendered_frames:
            w.write(f)
    (codec, pix_fmt, rate), back = read_back(path)
    assert (codec, pix_fmt, rate) == ("h264", "yuv420p", 24)
    assert len(back) == len(rendered_frames)
    for i, (a, b) in enumerate(zip(rendered_frames, back)):
        err = np.abs(a.astype(int) - b.astype(int)).mean()
        assert err < 3.0, f"frame {i}: mean error {err:.2f} levels"
        # Frame for frame: each decoded frame is closer to its own source than to a neighbour's.
        if i:
            assert err < np.abs(rendered_frames[i - 1].astype(int) - b.astype(int)).mean()
    assert [p.name for p in tmp_path.iterdir()] == ["clip.mp4"]


def test_faststart_puts_the_index_first(rendered_frames, tmp_path):
    path = tmp_path / "clip.mp4"
    with Mp4Writer(path, 30, 320, 240) as w:
        w.write(rendered_frames[0])
    data, boxes, i = path.read_bytes(), [], 0
    while i + 8 <= len(data):  # top-level ISO BMFF boxes: 32-bit size, 4-char type
        size = int.from_bytes(data[i:i + 4], "big")
        boxes.append(data[i + 4:i + 8].decode("latin-1"))
        if size < 8:
            break
        i += size
    assert boxes.index("moov") < boxes.index("mdat"), boxes


def test_odd_sizes_are_padded_to_even(rendered_frames, tmp_path):
    path = tmp_path / "odd.mp4"
    odd = [f[:239, :319] for f in rendered_frames[:3]]
    with pytest.warns(UserWarning, match="319x239 are written as 320x240"), Mp4Writer(path, 30, 319, 239) as w:
        for f in odd:
            w.write(np.ascontiguousarray(f))
    _, back = read_back(path)
    assert len(back) == 3 and back[0].shape == (240, 320, 3)


def test_failure_inside_the_block_leaves_no_file(rendered_frames, tmp_path):
    path = tmp_path / "broken.mp4"
    with pytest.raises(RuntimeError):
        with Mp4Writer(path, 30, 320, 240) as w:
            w.write(rendered_frames[0])
            raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []


def test_wrong_frame_shape_is_refused(rendered_frames, tmp_path):
    with pytest.raises(ValueError, match="expected a uint8 frame"):
        with Mp4Writer(tmp_path / "x.mp4", 30, 320, 240) as w:
            w.write(rendered_frames[0][:100])
    assert list(tmp_path.iterdir()) == []


def test_unwritable_path_fails_before_any_work(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(OutputPathError, match="choose another path"):
        Mp4Writer(blocker / "out.mp4", 30, 320, 240)


def test_zero_frames_keep_no_file(tmp_path):
    from physrig import VideoWriteError

    with pytest.raises(VideoWriteError, match="no frames were written"):
        with Mp4Writer(tmp_path / "empty.mp4", 30, 64, 64):
            pass
    assert list(tmp_path.iterdir()) == []


def test_colours_survive_the_coding(tmp_path):
    # The RGB -> YUV conversion's matrix and range must be the ones a player assumes for an
    # untagged yuv420p stream (BT.601, limited range): flat patches of primaries, white, skin
    # and the render's background come back within 3 levels at their centres (a full-range
    # or BT.709 matrix shifts some of them by 10-40).
    colours = [(255, 0, 0), (0, 255, 0), (0, 0, 255), (255, 255, 255), (200, 150, 100), (41, 43, 51)]
    image = np.zeros((240, 320, 3), np.uint8)
    for i, c in enumerate(colours):
        image[:, i * 53:(i + 1) * 53] = c
    path = tmp_path / "colours.mp4"
    with Mp4Writer(path, 30, 320, 240, crf=18) as w:
        for _ in range(3):
            w.write(image)
    _, back = read_back(path)
    for i, c in enumerate(colours):
        assert np.abs(back[0][120, i * 53 + 26].astype(int) - c).max() <= 3, (c, back[0][120, i * 53 + 26])
