"""Procedural cloth and scene textures, and the camera's imperfections, for synthetic images that look like real
robot scenes.

Cloth (:data:`CLOTHS`): plain jersey in the colours garments mostly have (white, greys, black, navy, beige and muted
colours), denim (indigo twill), knits (ribs), stripes and prints (dots, checks); a share of the plain tops carry a
chest graphic (a word or two in block letters, or a badge), as so many real T-shirts and sweaters do. Relief (jersey
loops, twill ribs, knit ribs) is a height field shaded into the texture like a normal map lit from the upper left, so
the cloth shows its weave under MuJoCo's plain shading. Scene surfaces: wooden boards (the In-Lab table, the CTU
floor) and a painted lab wall. Every texture is a pure function of its parameters and seed.

The images themselves get what a real camera adds (:func:`camera_effects`): sensor noise, slight defocus blur and
JPEG compression.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

#: Cloth kinds, drawn with the weights of :data:`CLOTH_WEIGHTS`.
CLOTHS: tuple[str, ...] = ("jersey", "denim", "knit", "stripes", "print")
CLOTH_WEIGHTS: tuple[float, ...] = (0.45, 0.2, 0.12, 0.12, 0.11)

#: Share of plain (jersey, knit) upper-body garments drawn with a chest graphic.
GRAPHIC_P = 0.3

#: Garment colours (RGB in [0, 1]) real garments mostly have; jersey, knit and stripes draw from these.
PALETTE: dict[str, tuple[float, float, float]] = {
    "white": (0.92, 0.92, 0.9),
    "light_grey": (0.72, 0.72, 0.72),
    "grey": (0.5, 0.5, 0.52),
    "charcoal": (0.25, 0.25, 0.27),
    "black": (0.08, 0.08, 0.09),
    "navy": (0.1, 0.13, 0.3),
    "beige": (0.78, 0.7, 0.57),
    "olive": (0.38, 0.4, 0.25),
    "burgundy": (0.42, 0.1, 0.15),
    "sky": (0.5, 0.65, 0.82),
}
#: How often each palette colour is drawn (plain white, grey and black garments dominate real wardrobes).
PALETTE_WEIGHTS: tuple[float, ...] = (0.16, 0.1, 0.12, 0.1, 0.16, 0.1, 0.08, 0.06, 0.06, 0.06)


@dataclass(frozen=True)
class Cloth:
    """One garment's material.

    Attributes:
        kind: one of :data:`CLOTHS`.
        rgb: main colour, [0, 1].
        rgb2: second colour (stripes, prints), [0, 1].
        scale: pattern repeats across the texture (the texture spans the whole garment).
        relief: strength of the shaded relief, 0 = flat.
        seed: the texture's noise seed.
        graphic_seed: seed of a chest graphic (:func:`draw_graphic`); 0 = none.
    """

    kind: str = "jersey"
    rgb: tuple[float, float, float] = PALETTE["grey"]
    rgb2: tuple[float, float, float] = PALETTE["white"]
    scale: float = 40.0
    relief: float = 0.5
    seed: int = 0
    graphic_seed: int = 0


def _palette_colour(rng: np.random.Generator, jitter: float = 0.04) -> tuple[float, float, float]:
    names = list(PALETTE)
    p = np.asarray(PALETTE_WEIGHTS) / np.sum(PALETTE_WEIGHTS)
    base = np.asarray(PALETTE[names[int(rng.choice(len(names), p=p))]], np.float64)
    rgb = np.clip(base * rng.uniform(0.85, 1.12) + rng.uniform(-jitter, jitter, 3), 0.0, 1.0)
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]))


def sample_cloth(rng: np.random.Generator, upper: bool = False) -> Cloth:
    """Draw a cloth: kind by :data:`CLOTH_WEIGHTS`, colours from :data:`PALETTE` (denim: an indigo shade); for an
    ``upper`` garment of plain cloth, a chest graphic with probability :data:`GRAPHIC_P`."""
    p = np.asarray(CLOTH_WEIGHTS) / np.sum(CLOTH_WEIGHTS)
    kind = CLOTHS[int(rng.choice(len(CLOTHS), p=p))]
    rgb, rgb2 = _palette_colour(rng), _palette_colour(rng)
    if kind == "denim":
        shade = rng.uniform(0.55, 1.25)
        rgb = tuple(float(c) for c in np.clip(np.array([0.12, 0.2, 0.38]) * shade, 0, 1))  # type: ignore[assignment]
        rgb2 = (0.75, 0.78, 0.85)
    scale = {"jersey": 60.0, "denim": 70.0, "knit": 25.0, "stripes": 8.0, "print": 10.0}[kind]
    cloth = Cloth(kind, rgb, rgb2, float(scale * rng.uniform(0.6, 1.5)), float(rng.uniform(0.3, 1.0)),
                  int(rng.integers(2**31)))  # fmt: skip
    if upper and kind in ("jersey", "knit") and rng.random() < GRAPHIC_P:
        cloth = replace(cloth, graphic_seed=int(rng.integers(1, 2**31)))
    return cloth


def draw_graphic(albedo: np.ndarray, seed: int) -> np.ndarray:
    """Print a chest graphic into ``albedo (size, size, 3) float32`` (u right, v up, spanning the garment's box):
    one or two words of 3-8 block letters or a badge (disc, ring or panel), 25-55 % of the garment's width, centred
    a little above the middle, in a colour far from the cloth's (a light print on dark cloth, dark on light)."""
    rng = np.random.default_rng(seed)
    size = albedo.shape[0]
    base = albedo.mean(axis=(0, 1))
    ink_rgb = np.asarray(_palette_colour(rng), np.float32)
    if abs(float(ink_rgb.mean() - base.mean())) < 0.35:
        ink_rgb = np.full(3, 0.9 if base.mean() < 0.5 else 0.1, np.float32)
    ink = np.zeros((size, size), np.uint8)
    width = rng.uniform(0.25, 0.55) * size
    cx, cy = size * rng.uniform(0.44, 0.56), size * (1.0 - rng.uniform(0.55, 0.68))  # in the upright drawing
    if rng.random() < 0.65:
        letters = "ABCDEFGHIJKLMNOPRSTUVWYZ"
        lines = ["".join(rng.choice(list(letters), int(rng.integers(3, 9)))) for _ in range(int(rng.integers(1, 3)))]
        thick = int(rng.integers(1, 4)) * max(1, size // 128)
        font = cv2.FONT_HERSHEY_DUPLEX if rng.random() < 0.5 else cv2.FONT_HERSHEY_SIMPLEX
        (tw, th), _ = cv2.getTextSize(max(lines, key=len), font, 1.0, thick)
        scale = width / max(tw, 1)
        step = 1.5 * th * scale
        for i, line in enumerate(lines):
            (lw, _), _ = cv2.getTextSize(line, font, scale, thick)
            y = cy + (i - 0.5 * (len(lines) - 1)) * step + 0.5 * th * scale
            cv2.putText(ink, line, (int(cx - lw / 2), int(y)), font, scale, 255, thick, cv2.LINE_AA)
    else:
        shape = int(rng.integers(3))
        r = int(0.5 * width)
        if shape == 0:
            cv2.circle(ink, (int(cx), int(cy)), r, 255, -1, cv2.LINE_AA)
        elif shape == 1:
            cv2.circle(ink, (int(cx), int(cy)), r, 255, max(2, r // 5), cv2.LINE_AA)
        else:
            h = int(r * rng.uniform(0.4, 0.9))
            cv2.rectangle(ink, (int(cx) - r, int(cy) - h), (int(cx) + r, int(cy) + h), 255, -1)
    # MuJoCo puts texture row r at v = r / size (row 0 at the garment's bottom): drawn upright, then flipped.
    a = (np.flipud(ink).astype(np.float32) / 255.0 * rng.uniform(0.75, 1.0))[..., None]
    return albedo * (1 - a) + ink_rgb[None, None] * a


def _smooth_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """(size, size) float32 smooth noise in about [-1, 1]: a ``cells x cells`` random grid, bicubic upsampled."""
    grid = rng.uniform(-1, 1, (cells + 3, cells + 3)).astype(np.float32)
    big = cv2.resize(grid, (size + 3 * size // cells, size + 3 * size // cells), interpolation=cv2.INTER_CUBIC)
    o = size // cells
    return big[o : o + size, o : o + size]


def _shade(albedo: np.ndarray, height: np.ndarray, strength: float) -> np.ndarray:
    """Light a height field from the upper left (a baked normal map) and multiply it into ``albedo``."""
    gy, gx = (np.asarray(g, np.float32) for g in np.gradient(height.astype(np.float32)))
    light = 1.0 + strength * (-0.7 * gx - 0.7 * gy)
    return np.clip(albedo * light[..., None], 0.0, 1.0)


def cloth_texture(cloth: Cloth, size: int = 256) -> np.ndarray:
    """(size, size, 3) uint8 RGB texture of ``cloth`` spanning the whole garment (u right, v up)."""
    if cloth.kind not in CLOTHS:
        raise ValueError(f"unknown cloth {cloth.kind!r}; known: {', '.join(CLOTHS)}")
    rng = np.random.default_rng(cloth.seed)
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / size
    f = cloth.scale * 2 * np.pi
    rgb, rgb2 = np.asarray(cloth.rgb, np.float32), np.asarray(cloth.rgb2, np.float32)
    mottle = 0.04 * _smooth_noise(rng, size, 6)
    grain = rng.normal(0, 0.015, (size, size)).astype(np.float32)
    if cloth.kind == "jersey":
        height = 0.5 * np.sin(f * x) + 0.3 * rng.normal(0, 1, (size, size)).astype(np.float32)
        albedo = np.broadcast_to(rgb, (size, size, 3)) * (1 + mottle + grain)[..., None]
    elif cloth.kind == "denim":
        twill = np.sin(f * (x + y))
        weft = (rng.random((size, size)) < 0.12).astype(np.float32)
        fade = 0.12 * _smooth_noise(rng, size, 4)
        albedo = rgb[None, None] * (1 + fade + 0.08 * twill + grain)[..., None]
        albedo = albedo * (1 - 0.35 * weft[..., None]) + rgb2[None, None] * 0.35 * weft[..., None]
        height = twill
    elif cloth.kind == "knit":
        rib = np.abs(np.sin(0.5 * f * x))
        chevron = np.abs(np.sin(f * (y + 0.25 * np.abs(np.sin(0.5 * f * x)))))
        height = rib + 0.4 * chevron
        albedo = rgb[None, None] * (0.85 + 0.15 * rib + mottle + grain)[..., None]
    elif cloth.kind == "stripes":
        duty = rng.uniform(0.3, 0.7)
        band = ((y * cloth.scale) % 1.0 < duty).astype(np.float32)
        band = cv2.GaussianBlur(band, (0, 0), 0.6)
        albedo = rgb[None, None] * band[..., None] + rgb2[None, None] * (1 - band[..., None])
        albedo = albedo * (1 + mottle + grain)[..., None]
        height = 0.5 * np.sin(4 * f * x)
    else:  # print: dots or checks
        if rng.random() < 0.5:
            cx = (x * cloth.scale) % 1.0 - 0.5
            cy = (y * cloth.scale + 0.5 * (np.floor(x * cloth.scale) % 2)) % 1.0 - 0.5
            ink = (cx**2 + cy**2 < rng.uniform(0.03, 0.09)).astype(np.float32)
        else:
            ink = 0.5 * (((x * cloth.scale) % 1.0 < 0.5).astype(np.float32) + ((y * cloth.scale) % 1.0 < 0.5))
        ink = cv2.GaussianBlur(ink, (0, 0), 0.7)
        albedo = rgb[None, None] * (1 - ink[..., None]) + rgb2[None, None] * ink[..., None]
        albedo = albedo * (1 + mottle + grain)[..., None]
        height = 0.5 * np.sin(4 * f * x)
    if cloth.graphic_seed:
        albedo = draw_graphic(np.asarray(albedo, np.float32), cloth.graphic_seed)
    out = _shade(np.asarray(albedo, np.float32), height * (cloth.relief / max(cloth.scale, 1.0)) * size / 40.0, 1.0)
    return np.round(out * 255).astype(np.uint8)


def wood_texture(rng: np.random.Generator, size: int = 512, boards: int = 6) -> np.ndarray:
    """(size, size, 3) uint8 wooden boards (long along u): oak, grey-washed or beech tones, grain, dark joints."""
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / size
    oak, washed, beech = np.array([0.78, 0.64, 0.46]), np.array([0.74, 0.69, 0.62]), np.array([0.66, 0.56, 0.44])
    tones = (oak, washed, beech)
    base = tones[int(rng.integers(len(tones)))] * rng.uniform(0.8, 1.1) + rng.uniform(-0.04, 0.04, 3)
    base = base + rng.uniform(0.2, 0.6) * (base.mean() - base)  # real floors and tables look washed out on camera
    edges = np.sort(rng.uniform(0, 1, boards - 1))
    board = np.searchsorted(edges, y).astype(np.float32)
    tone = rng.uniform(0.88, 1.1, boards)[board.astype(int)]
    warp = 0.02 * _smooth_noise(rng, size, 5)
    grain = 0.025 * np.sin(2 * np.pi * (140 * (y + warp) + 4 * _smooth_noise(rng, size, 3)))
    albedo = base[None, None] * (tone + grain + 0.03 * _smooth_noise(rng, size, 12))[..., None]
    joint = np.min(np.abs(y[..., None] - edges[None, None]), axis=-1) < 1.2 / size
    offset = rng.uniform(0, 1, boards)[board.astype(int)]
    ends = (((x + offset) % 0.5) < 1.2 / size) & (~joint)
    albedo[joint | ends] *= 0.55
    return np.round(np.clip(albedo, 0, 1) * 255).astype(np.uint8)


def wall_texture(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """(size, size, 3) uint8 painted wall: light grey or off-white, a soft gradient and faint blotches."""
    y = np.mgrid[0:size, 0:size][0].astype(np.float32) / size
    base = np.array([0.8, 0.8, 0.8]) * rng.uniform(0.75, 1.0) + rng.uniform(-0.03, 0.03, 3)
    albedo = base[None, None] * (1 - 0.12 * y + 0.02 * _smooth_noise(rng, size, 8))[..., None]
    return np.round(np.clip(albedo, 0, 1) * 255).astype(np.uint8)


def png_bytes(rgb: np.ndarray) -> bytes:
    """PNG encoding of an (H, W, 3) uint8 RGB image (for MuJoCo's in-memory assets)."""
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]))
    if not ok:
        raise RuntimeError("could not encode a texture as PNG")
    return bytes(buf.tobytes())


def camera_effects(rgb: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, int]:
    """What a real camera adds to a rendered frame: slight defocus (Gaussian blur, sigma 0-1 px, half the frames),
    sensor noise (sigma 1-4 grey levels, stronger in the dark), and the JPEG quality to save it with (60-95).

    Args:
        rgb: (H, W, 3) uint8 rendered frame.
        rng: the sample's generator.

    Returns:
        ``(rgb (H, W, 3) uint8, jpeg_quality)``.
    """
    img = rgb.astype(np.float32)
    if rng.random() < 0.5:
        img = np.asarray(cv2.GaussianBlur(img, (0, 0), float(rng.uniform(0.3, 1.0))), np.float32)
    sigma = float(rng.uniform(1.0, 4.0))
    shot = np.sqrt(np.maximum(255.0 - img, 0.0) / 255.0)  # darker pixels are noisier
    noisy = img + rng.normal(0.0, 1.0, img.shape).astype(np.float32) * sigma * (0.5 + shot)
    return np.clip(np.round(noisy), 0, 255).astype(np.uint8), int(rng.integers(60, 96))
