"""Reference predictions of the SAMOSA authors' MP LSTM, for samosa-mp's tests.

Runs the published state dict with PyTorch exactly as the README of
../shared/data describes (window translated by the oldest box's centre, LSTM
from zero states, head on the last step, translation added back, first four
outputs clamped at 0) and writes crates/samosa-mp/tests/fixtures/mp_reference.json.

    /work/venv/sam2ref/bin/python tools/mp_reference.py
"""
import json
import os

import torch

HERE = os.path.dirname(os.path.abspath(__file__))
PTH = os.path.join(HERE, "..", "..", "shared", "data", "reference", "samosa_mp_lstm.pth")
OUT = os.path.join(HERE, "..", "crates", "samosa-mp", "tests", "fixtures", "mp_reference.json")


class MP(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.rnn = torch.nn.LSTM(8, 64, num_layers=4, batch_first=True)
        self.fc = torch.nn.Linear(64, 8)

    def forward(self, x):
        out, _ = self.rnn(x)
        return self.fc(out[:, -1])


def predict(model, window):
    w = torch.tensor(window, dtype=torch.float32)
    cx = w[0, 0] + w[0, 2] / 2
    cy = w[0, 1] + w[0, 3] / 2
    w = w.clone()
    w[:, 0] -= cx
    w[:, 1] -= cy
    with torch.no_grad():
        o = model(w[None])[0]
    o[0] += cx
    o[1] += cy
    o[:4] = o[:4].clamp(min=0)
    return [float(v) for v in o]


def main():
    model = MP()
    model.load_state_dict(torch.load(PTH, map_location="cpu"))
    model.eval()
    windows = {
        "moving": [[400 + 10 * t, 300, 100, 80, 10, 0, 0, 0] for t in range(5)],
        "static": [[500, 500, 50, 50, 0, 0, 0, 0] for _ in range(5)],
        # A less regular window: accelerating, turning and growing.
        "irregular": [
            [120.0, 80.0, 40.0, 30.0, 2.0, 1.0, 0.0, 0.0],
            [124.0, 80.5, 41.0, 30.0, 4.0, 0.5, 1.0, 0.0],
            [130.0, 79.0, 42.5, 31.0, 6.0, -1.5, 1.5, 1.0],
            [137.0, 76.0, 43.0, 31.5, 7.0, -3.0, 0.5, 0.5],
            [143.0, 71.0, 45.0, 32.0, 6.0, -5.0, 2.0, 0.5],
        ],
    }
    out = {name: {"window": w, "predicted": predict(model, w)} for name, w in windows.items()}
    with open(OUT, "w") as f:
        json.dump(out, f, indent=1)
    for name, v in out.items():
        print(name, [round(x, 3) for x in v["predicted"]])


if __name__ == "__main__":
    main()
