"""Our JSON calibration format (read and write).

```json
{"cameras": [{"name": "cam01", "image_size": [1088, 1920],
              "K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], "dist": [k1, k2, p1, p2, k3],
              "R": [[...], [...], [...]], "t": [tx, ty, tz]}]}
```
`R`, `t` map world to camera (`x_cam = R @ x_world + t`), `t` in metres; `K` in pixels; OpenCV conventions.
"""

from __future__ import annotations

import json

import numpy as np

from smplx_jax.cameras import Cameras
from smplx_jax.io._atomic import atomic_write
from smplx_jax.io._camera_checks import build_cameras

CAMERA_KEYS = ("name", "image_size", "K", "dist", "R", "t")


def read_json_cameras(path, text: str) -> Cameras:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as error:
        raise ValueError(f"{path}: not valid JSON ({error})") from None
    if not isinstance(data, dict) or not isinstance(data.get("cameras"), list):
        found = sorted(data) if isinstance(data, dict) else type(data).__name__
        raise ValueError(f"{path}: expected an object with a 'cameras' list, found {found}")
    entries = []
    for index, entry in enumerate(data["cameras"]):
        if not isinstance(entry, dict):
            raise ValueError(f"{path}: cameras[{index}] is a {type(entry).__name__}, expected an object with keys "
                             f"{list(CAMERA_KEYS)}")
        missing = [key for key in CAMERA_KEYS if key not in entry]
        if missing:
            raise ValueError(f"{path}: cameras[{index}] ({entry.get('name', 'unnamed')!r}) lacks keys {missing}; "
                             f"expected keys {list(CAMERA_KEYS)}")
        unknown = sorted(set(entry) - set(CAMERA_KEYS))
        if unknown:
            raise ValueError(f"{path}: cameras[{index}] ({entry['name']!r}) has unknown keys {unknown}; "
                             f"expected keys {list(CAMERA_KEYS)}")
        entries.append({key: entry[key] for key in CAMERA_KEYS})
    return build_cameras(str(path), entries)


def write_json_cameras(cameras: Cameras, path) -> None:
    cameras_list = []
    for c, name in enumerate(cameras.names):
        cameras_list.append({
            "name": name,
            "image_size": [int(v) for v in np.asarray(cameras.image_size[c])],
            "K": np.asarray(cameras.K[c], dtype=np.float64).tolist(),
            "dist": np.asarray(cameras.dist[c], dtype=np.float64).tolist(),
            "R": np.asarray(cameras.R[c], dtype=np.float64).tolist(),
            "t": np.asarray(cameras.t[c], dtype=np.float64).tolist(),
        })
    with atomic_write(path) as temp:
        temp.write_text(json.dumps({"cameras": cameras_list}, indent=2) + "\n")
