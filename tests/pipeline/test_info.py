"""``physrig info``."""

from pipeline import cache_home


def test_info_names_platform_cache_and_assets(physrig, default_rig_path):
    proc = physrig("info")
    assert proc.returncode == 0, proc.stderr
    assert "OpenGL platform: egl" in proc.stdout or "OpenGL platform: osmesa" in proc.stdout
    assert f"cache directory: {cache_home()}" in proc.stdout
    assert "asset rig" in proc.stdout and "ok" in proc.stdout
    assert "onnxruntime" in proc.stdout and "pyrender-maintained" in proc.stdout


def test_info_follows_the_requested_platform(physrig):
    proc = physrig("info", env={"PHYSRIG_GL": "osmesa"})
    assert "OpenGL platform: osmesa" in proc.stdout
