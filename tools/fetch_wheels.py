"""Download the wheels that blender_manifest.toml lists into ./wheels (the build step).

The manifest is the single source of truth: each listed file name is parsed into
(package, version, python tag, abi, platform) and fetched with pip for that platform."""
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def wheel_files(manifest=ROOT / "blender_manifest.toml"):
    with open(manifest, "rb") as f:
        return [ROOT / w for w in tomllib.load(f).get("wheels", [])]


def fetch(path):
    name, version, py, abi, platform = path.stem.split("-")[:5]
    cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps",
           "--only-binary=:all:", "-d", str(path.parent), f"{name}=={version}"]
    if platform != "any":   # a compiled wheel: ask for exactly its interpreter and platform
        # a compressed tag set (manylinux2014_x86_64.manylinux_2_17_x86_64) is one
        # --platform per tag
        cmd += [a for tag in platform.split(".") for a in ("--platform", tag)]
        cmd += ["--implementation", "cp",
                "--python-version", py[2] + "." + py[3:], "--abi", abi]
    subprocess.run(cmd, check=True)
    if not path.exists():
        raise SystemExit(f"pip fetched {name} {version} for {platform} but not {path.name}")


def main():
    missing = [w for w in wheel_files() if not w.exists()]
    for w in missing:
        w.parent.mkdir(parents=True, exist_ok=True)
        fetch(w)
    print(f"wheels: {len(wheel_files())} listed, {len(missing)} downloaded, in {ROOT / 'wheels'}")


if __name__ == "__main__":
    main()
