"""Reference values for frame preprocessing: PIL's bicubic resize (as
sam2/utils/misc.py::_load_img_as_tensor uses it) on the decoded Crossing frame
stored in tests/fixtures/crossing_0001_rgb.safetensors, upscaled to 1024^2 and
shrunk (antialiased) to 173x97. Writes tests/fixtures/preprocess_pil.safetensors.
    /work/venv/sam2ref/bin/python tools/fixtures_preprocess.py
"""
import os
import sys

import numpy as np
from PIL import Image

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import seeded  # noqa: E402

rgb = seeded.crossing_frame_u8()
img = Image.fromarray(rgb)
out = {}
big = np.array(img.resize((1024, 1024)))  # PIL's default filter for RGB is BICUBIC
seeded.compact(out, "up1024", big.astype(np.float32))
small = np.array(img.resize((173, 97)))
seeded.whole(out, "down173x97", small)
path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "../tests/fixtures/preprocess_pil.safetensors")
seeded.save(out, path)
print("wrote", path, os.path.getsize(path))
