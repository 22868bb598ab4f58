"""Regenerates the README's pictures of each environment: `python docs/make_env_images.py`."""

from pathlib import Path

import numpy as np
from PIL import Image

import rili

OUT = Path(__file__).parent / "img"


def main() -> None:
    OUT.mkdir(exist_ok=True)
    for name in rili.ENVIRONMENTS:
        env = rili.make(name, render_mode="rgb_array")
        env.reset(seed=1)
        env.action_space.seed(1)
        rng = np.random.default_rng(1)
        frame = None
        for _ in range(env.horizon):
            # A plain sweep with a little noise, so each picture shows a whole interaction.
            action = np.clip(env.action_space.sample() * 0.3 + 0.6 * env.action_space.high * rng.choice([-1, 1]),
                             env.action_space.low, env.action_space.high)
            env.step(action)
            frame = env.render()
        Image.fromarray(frame).save(OUT / f"{name}.png")
        env.close()
        print("wrote", OUT / f"{name}.png")
    # One strip of the four paper environments for the README.
    height = 200
    images = [Image.open(OUT / f"{name}.png").convert("RGB") for name in ("circle", "driving", "robot", "tower")]
    images = [im.resize((round(im.width * height / im.height), height)) for im in images]
    strip = Image.new("RGB", (sum(im.width for im in images) + 10 * (len(images) - 1), height), (255, 255, 255))
    x = 0
    for im in images:
        strip.paste(im, (x, 0))
        x += im.width + 10
    strip.save(OUT / "environments.png")
    print("wrote", OUT / "environments.png")


if __name__ == "__main__":
    main()
