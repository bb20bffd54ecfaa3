"""Ray-cast rendering of a lunar scene for one camera (open3d ``RaycastingScene``, CPU).

Per pixel: one primary ray (through the lens model, distortion included), one shadow ray
toward the sun, a texture sampled at the 3D hit point, and a regolith reflectance
(Lommel-Seeliger for the ground, Lambert for rock). The sky is black (the Moon) or a bright
cloudy analogue sky (a test yard on Earth), whose pattern depends only on the ray direction,
so it sits at infinity in both views.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import cv2
import numpy as np

from opal.synth.rocks import PlacedRock
from opal.synth.terrain import Terrain
from opal.synth.texture import MipTexture, make_fractal_noise

SKY_ID = -1
TERRAIN_ID = 0  # rock k has geometry id k + 1... see Scene.rock_of_geometry


class Sky(enum.Enum):
    """The sky behind the horizon."""

    BLACK = "black"  # the Moon
    CLOUDY = "cloudy"  # a bright analogue sky, like the thesis' test yard


@dataclass(frozen=True, slots=True, eq=False)
class CameraModel:
    """A camera's intrinsics and the unit ray of every pixel in its own (OpenCV) frame.

    rays_camera: (H * W, 3) float32 unit directions, row-major; distortion is inverted, so
    each ray is the one the distorted lens maps to that pixel.
    """

    K: np.ndarray
    dist: np.ndarray
    size: tuple[int, int]
    rays_camera: np.ndarray

    @staticmethod
    def build(K: np.ndarray, dist: np.ndarray, size: tuple[int, int]) -> CameraModel:
        """Precompute the per-pixel rays (once per camera, not per frame)."""
        w, h = size
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pixels = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
        if np.any(dist != 0):
            # iterate to convergence: the default 5 iterations leave errors toward the corners
            normalized = cv2.undistortPoints(
                pixels, K, dist,
                criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10),
            ).reshape(-1, 2)
        else:
            normalized = (pixels.reshape(-1, 2) - K[:2, 2]) / np.diag(K)[:2]
        rays = np.concatenate([normalized, np.ones((normalized.shape[0], 1))], axis=1)
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        rays = rays.astype(np.float32)
        rays.setflags(write=False)
        return CameraModel(K=K, dist=dist, size=size, rays_camera=rays)

    def supersampled(self, factor: int) -> CameraModel:
        """The same camera with ``factor`` x ``factor`` pixels for each of this one's.

        Pixel (u, v) of this camera is the block factor * (u, v) .. factor * (u, v) + factor - 1
        of the fine one, centred on it: fine = factor * coarse + (factor - 1) / 2.
        """
        K = self.K.copy()
        K[:2] *= factor
        K[:2, 2] += (factor - 1) / 2.0
        w, h = self.size
        return CameraModel.build(K, self.dist, (w * factor, h * factor))

    @property
    def focal_px(self) -> float:
        """Horizontal focal length, pixels."""
        return float(self.K[0, 0])


@dataclass(frozen=True, slots=True, eq=False)
class Rendering:
    """One camera's view.

    radiance: (H, W) float32, linear, 1.0 = sunlit white Lambertian facing the sun.
    depth_m: (H, W) float32 camera-frame z of the hit, NaN for sky.
    rock_index: (H, W) int16, index into Scene.rocks of the rock seen, -1 ground, -2 sky.
    """

    radiance: np.ndarray
    depth_m: np.ndarray
    rock_index: np.ndarray


@dataclass(frozen=True, slots=True, kw_only=True)
class Lighting:
    """Sun and sky. Azimuth in the scene frame, from +x toward +y.

    ambient: the light every surface receives besides the sun (sky, earthshine, the regolith's
    own glow), in units of the sun's at normal incidence. sky_brightness scales the cloudy
    sky's radiance (1: its zenith about 0.9 of a sunlit white surface).
    """

    sun_elevation_rad: float
    sun_azimuth_rad: float
    ambient: float
    sky: Sky
    sky_brightness: float = 1.0

    @property
    def sun_direction(self) -> np.ndarray:
        """Unit vector toward the sun, scene frame."""
        ce = np.cos(self.sun_elevation_rad)
        return np.array([ce * np.cos(self.sun_azimuth_rad), ce * np.sin(self.sun_azimuth_rad),
                         np.sin(self.sun_elevation_rad)])


@dataclass(frozen=True, slots=True, kw_only=True)
class Surfaces:
    """How the ground and the rocks reflect (the defaults are the named scenarios' look).

    regolith_albedo: the ground's mean albedo; regolith_contrast: its texture's relative
    amplitude. grain_scale / rock_texture_scale: the textures' texel sizes, times ``texel_m``
    (2: grains and patches twice as large). rock_contrast: the relative amplitude of a rock's
    texture when the rock has none of its own. ground_relief_rad: see below.
    """

    regolith_albedo: float = 0.12
    regolith_contrast: float = 0.3
    grain_scale: float = 1.0
    rock_contrast: float = 0.45
    rock_texture_scale: float = 1.0
    # None: the ground is shaded by each 2 cm triangle's own normal (the named scenes, lit from
    # 20 degrees, keep the facets their figures were measured on; under a low sun they show as a
    # tiled floor). Else by the heightfield's interpolated normal tilted by a fine fractal relief
    # (clods, footprints, grains) whose slopes have this rms, radians, at the texture's texel
    ground_relief_rad: float | None = None


class Scene:
    """A static scene: terrain, rocks, lighting and textures, ready to ray-cast.

    A rock's albedo is its own (``PlacedRock.albedo``) or drawn between 0.16 and 0.24; its
    texture's contrast is its own or ``surfaces.rock_contrast``.
    """

    def __init__(self, terrain: Terrain, rocks: list[PlacedRock], lighting: Lighting,
                 rng: np.random.Generator, *, texel_m: float = 0.002, surfaces: Surfaces = Surfaces()) -> None:
        import open3d as o3d  # heavy: only the generator needs it

        self._o3d = o3d
        self.terrain = terrain
        self.rocks = rocks
        self.lighting = lighting
        self.surfaces = surfaces
        self.scene = o3d.t.geometry.RaycastingScene()
        vertices, triangles = terrain.mesh()
        self._terrain_id = self.scene.add_triangles(o3d.core.Tensor(vertices), o3d.core.Tensor(triangles))
        self._rock_of_geometry = {}
        for index, rock in enumerate(rocks):
            gid = self.scene.add_triangles(
                o3d.core.Tensor(rock.vertices_m.astype(np.float32)),
                o3d.core.Tensor(rock.triangles.astype(np.uint32)),
            )
            self._rock_of_geometry[gid] = index
        self._lookup = np.full(len(rocks) + 2, -1, dtype=np.int16)
        for gid, index in self._rock_of_geometry.items():
            self._lookup[gid] = index
        self._rock_scenes: dict[int, object] = {}
        # regolith: fine grain plus broad albedo patches; rock: coarser, more contrast
        grain_m = texel_m * surfaces.grain_scale
        self.ground_texture = MipTexture.from_image(
            0.55 * make_fractal_noise(2048, beta=1.6, rng=rng)
            + 0.45 * make_fractal_noise(2048, beta=2.6, rng=rng), grain_m)
        # grains below the broad texture's texel, seen only near the camera (the mip fades them)
        self.grain_texture = MipTexture.from_image(make_fractal_noise(1024, beta=1.0, rng=rng),
                                                   grain_m / 4)
        self.rock_texture = MipTexture.from_image(make_fractal_noise(1024, beta=1.5, rng=rng),
                                                  texel_m * surfaces.rock_texture_scale)
        self.sky_texture = MipTexture.from_image(make_fractal_noise(512, beta=3.0, rng=rng), 1.0 / 256)
        self.rock_albedo = rng.uniform(0.16, 0.24, size=max(len(rocks), 1))
        self._relief: tuple[MipTexture, MipTexture] | None = None
        if surfaces.ground_relief_rad is not None:
            # slopes of a fractal relief, scaled to the asked rms (x along the texture's columns);
            # its slopes fall slowly with scale (beta 3.6: half the rms 5 octaves, 6 cm, up), so
            # relief shades the ground near and far, as clods and ripples do
            height = make_fractal_noise(2048, beta=3.6, rng=rng)
            slope_x = (np.roll(height, -1, axis=1) - np.roll(height, 1, axis=1)) / 2.0
            slope_y = (np.roll(height, -1, axis=0) - np.roll(height, 1, axis=0)) / 2.0
            scale = np.tan(surfaces.ground_relief_rad) / np.sqrt(np.mean(slope_x**2 + slope_y**2))
            self._relief = (MipTexture.from_image(scale * slope_x, grain_m),
                            MipTexture.from_image(scale * slope_y, grain_m))
        self.rock_contrast = np.full(max(len(rocks), 1), surfaces.rock_contrast, dtype=np.float32)
        for index, rock in enumerate(rocks):
            if rock.albedo is not None:
                self.rock_albedo[index] = rock.albedo
            if rock.texture_contrast is not None:
                self.rock_contrast[index] = rock.texture_contrast

    def rock_scene(self, index: int):
        """Return (and cache) a ray-casting scene holding rock ``index`` alone."""
        if index not in self._rock_scenes:
            o3d = self._o3d
            scene = o3d.t.geometry.RaycastingScene()
            rock = self.rocks[index]
            scene.add_triangles(o3d.core.Tensor(rock.vertices_m.astype(np.float32)),
                                o3d.core.Tensor(rock.triangles.astype(np.uint32)))
            self._rock_scenes[index] = scene
        return self._rock_scenes[index]

    def cast(self, origins: np.ndarray, directions: np.ndarray, scene=None) -> dict[str, np.ndarray]:
        """Cast (N, 3) rays; return t_hit (N,), geometry_ids (N,), normals (N, 3)."""
        scene = self.scene if scene is None else scene
        rays = np.concatenate([origins, directions], axis=1).astype(np.float32)
        result = scene.cast_rays(self._o3d.core.Tensor(rays))
        return {"t_hit": result["t_hit"].numpy(), "geometry_ids": result["geometry_ids"].numpy(),
                "normals": result["primitive_normals"].numpy()}

    def render(self, T_scene_camera: np.ndarray, camera: CameraModel) -> Rendering:
        """Render the view of a camera at ``T_scene_camera`` ((4, 4), camera to scene)."""
        w, h = camera.size
        R = T_scene_camera[:3, :3].astype(np.float32)
        origin = T_scene_camera[:3, 3].astype(np.float32)
        directions = camera.rays_camera @ R.T
        origins = np.broadcast_to(origin, directions.shape)
        hit = self.cast(origins, directions)
        t_hit = hit["t_hit"]
        is_hit = np.isfinite(t_hit)
        gid = hit["geometry_ids"].astype(np.int64)
        rock_index = np.full(t_hit.shape, -2, dtype=np.int16)
        rock_index[is_hit] = np.where(gid[is_hit] == self._terrain_id, -1,
                                      self._lookup[np.clip(gid[is_hit], 0, self._lookup.size - 1)])
        radiance = np.zeros(t_hit.shape, dtype=np.float32)

        idx = np.flatnonzero(is_hit)
        points = origin + directions[idx] * t_hit[idx, None]
        normals = hit["normals"][idx]
        relief = self._relief is not None
        if relief:  # the heightfield's own smooth normal, not its 2 cm triangles'
            ground = np.flatnonzero(rock_index[idx] == -1)
            normals[ground] = self.terrain.normal_at(points[ground, 0], points[ground, 1]).astype(np.float32)
        view = directions[idx]
        flip = np.sum(normals * view, axis=1) > 0  # face the camera whatever the winding
        normals[flip] *= -1.0
        sun = self.lighting.sun_direction.astype(np.float32)
        cos_i = np.clip(normals @ sun, 0.0, None)
        cos_e = np.clip(-np.sum(normals * view, axis=1), 1e-3, None)
        if relief:  # the sun sees the fine relief; the view's geometry stays the surface's
            bumped = self._relief_normals(points[ground], t_hit[idx][ground] / camera.focal_px, cos_e[ground])
            cos_i[ground] = np.clip(bumped @ sun, 0.0, None)
        lit = self._lit(points, normals, sun) & (cos_i > 0)

        # filter at the pixel's footprint across the view (t / f); along the view it is longer
        # at grazing angles, which _ground_texture integrates; blurring across instead would
        # smear far regolith into horizontal streaks that no stereo matcher can shift
        footprint = t_hit[idx] / camera.focal_px
        albedo = np.empty(idx.size, dtype=np.float32)
        on_rock = rock_index[idx] >= 0
        g = np.flatnonzero(~on_rock)
        texture = self._ground_texture(points[g], view[g], footprint[g], cos_e[g])
        surfaces = self.surfaces
        albedo[g] = surfaces.regolith_albedo * np.clip(1.0 + surfaces.regolith_contrast * texture, 0.2, None)
        r = np.flatnonzero(on_rock)
        if r.size:
            weights = np.abs(normals[r]) ** 4
            weights /= weights.sum(axis=1, keepdims=True)
            planar = (
                weights[:, 0] * self.rock_texture.sample(points[r, 1], points[r, 2], footprint[r])
                + weights[:, 1] * self.rock_texture.sample(points[r, 0], points[r, 2], footprint[r])
                + weights[:, 2] * self.rock_texture.sample(points[r, 0], points[r, 1], footprint[r])
            )
            base = self.rock_albedo[rock_index[idx][r]]
            contrast = self.rock_contrast[rock_index[idx][r]]
            albedo[r] = base * np.clip(1.0 + contrast * planar, 0.2, None)
        # Lommel-Seeliger for the porous regolith (flat limb, bright at grazing view); Lambert for rock
        direct = np.where(on_rock, cos_i, 2.0 * cos_i / (cos_i + cos_e))
        radiance[idx] = albedo * (self.lighting.ambient + np.where(lit, direct, 0.0))

        sky = np.flatnonzero(~is_hit)
        if sky.size and self.lighting.sky is Sky.CLOUDY:
            d = directions[sky]
            azimuth = np.arctan2(d[:, 1], d[:, 0])
            elevation = np.arcsin(np.clip(d[:, 2], -1, 1))
            clouds = self.sky_texture.sample(azimuth, 2.5 * elevation, np.full(sky.size, 1.0 / camera.focal_px))
            pattern = np.clip(0.55 + 0.25 * elevation + 0.12 * clouds, 0.2, 1.0)
            radiance[sky] = self.lighting.sky_brightness * pattern

        depth = np.full(t_hit.shape, np.nan, dtype=np.float32)
        depth[idx] = t_hit[idx] * camera.rays_camera[idx, 2]
        return Rendering(radiance=radiance.reshape(h, w), depth_m=depth.reshape(h, w),
                         rock_index=rock_index.reshape(h, w))

    def _ground_texture(self, points: np.ndarray, view: np.ndarray, footprint: np.ndarray,
                        cos_e: np.ndarray) -> np.ndarray:
        """Regolith texture with anisotropic filtering, as a camera pixel integrates it.

        Seen at a grazing angle, a pixel covers ``footprint / cos_e`` of ground along the view
        and ``footprint`` across it. Mip levels pick the across size; 2, 4 or 8 samples spread
        along the view (as many as the footprint is longer than wide) average the rest, so far
        ground is neither smeared sideways nor aliased down the rows (aliasing would differ
        between two slightly rotated cameras).
        """
        def sample(x: np.ndarray, y: np.ndarray, size: np.ndarray) -> np.ndarray:
            return self.ground_texture.sample(x, y, size) + 0.6 * self.grain_texture.sample(x, y, size)

        along = np.clip(1.0 / np.maximum(cos_e, 1e-3), 1.0, 16.0)
        texture = np.zeros(points.shape[0], dtype=np.float32)
        direction = view[:, :2] / np.maximum(np.linalg.norm(view[:, :2], axis=1, keepdims=True), 1e-9)
        # as many taps as the footprint is longer than wide (GPU anisotropic filtering), up to 8
        taps_of = np.where(along <= 1.5, 1, np.where(along <= 3.0, 2, np.where(along <= 6.0, 4, 8)))
        for taps in (1, 2, 4, 8):
            group = taps_of == taps
            if not group.any():
                continue
            if taps == 1:
                texture[group] = sample(points[group, 0], points[group, 1], footprint[group])
                continue
            length = (along[group] - 1.0) * footprint[group]  # the extra extent along the view
            accumulated = np.zeros(int(group.sum()), dtype=np.float32)
            for offset in (np.arange(taps) + 0.5) / taps - 0.5:
                x = points[group, 0] + offset * length * direction[group, 0]
                y = points[group, 1] + offset * length * direction[group, 1]
                accumulated += sample(x, y, footprint[group]) / taps
            texture[group] = accumulated
        return texture

    def _relief_normals(self, points: np.ndarray, footprint: np.ndarray, cos_e: np.ndarray) -> np.ndarray:
        """Unit normals (N, 3) of the ground with its fine relief, at (N, 3) scene points.

        The relief's slopes are filtered at the pixel's footprint along the view (the longer
        side at grazing angles), so far relief averages out rather than aliasing differently in
        the two views.
        """
        slopes = self.terrain.slope_at(points[:, 0], points[:, 1])
        size = footprint * np.clip(1.0 / cos_e, 1.0, 16.0)
        relief_x, relief_y = (texture.sample(points[:, 0], points[:, 1], size) for texture in self._relief)
        bumped = np.stack([-(slopes[:, 0] + relief_x), -(slopes[:, 1] + relief_y), np.ones(points.shape[0])], axis=1)
        return (bumped / np.linalg.norm(bumped, axis=1, keepdims=True)).astype(np.float32)

    def _lit(self, points: np.ndarray, normals: np.ndarray, sun: np.ndarray) -> np.ndarray:
        """Whether each surface point sees the sun (a shadow ray toward it hits nothing)."""
        if points.shape[0] == 0:
            return np.zeros(0, dtype=bool)
        origins = points + 1e-3 * normals
        directions = np.broadcast_to(sun, points.shape)
        return ~np.isfinite(self.cast(origins, directions)["t_hit"])


def area_mean(image: np.ndarray, factor: int) -> np.ndarray:
    """(H * factor, W * factor) -> (H, W): the mean of each factor x factor block."""
    if factor == 1:
        return image
    h, w = image.shape[0] // factor, image.shape[1] // factor
    return image.reshape(h, factor, w, factor).mean(axis=(1, 3)).astype(image.dtype)


def expose_image(radiance: np.ndarray, *, gain: float, noise_sigma: float, blur_sigma_px: float,
                 rng: np.random.Generator) -> np.ndarray:
    """Turn linear radiance into an 8-bit sensor image: lens blur, gain, gamma, noise.

    Args:
        radiance: (H, W) float32 linear radiance.
        gain: Exposure: grey value (0-255 linear) of radiance 1.0 before the gamma.
        noise_sigma: Read noise, grey levels; shot noise grows with the square root of signal.
        blur_sigma_px: Gaussian lens blur; 0 for none.

    Returns:
        (H, W) uint8.
    """
    image = radiance
    if blur_sigma_px > 0:
        image = cv2.GaussianBlur(image, (0, 0), blur_sigma_px)
    signal = np.clip(image * gain / 255.0, 0.0, None) ** (1 / 1.4) * 255.0  # mild gamma
    noisy = signal + rng.normal(0.0, 1.0, signal.shape) * np.sqrt(noise_sigma**2 + 0.05 * signal)
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)


def vignetting_falloff(size: tuple[int, int], strength: float) -> np.ndarray:
    """The lens' relative illumination: 1 at the centre, 1 - strength in the corners.

    Falls with the square of the distance from the image centre (the leading term of the
    cos^4 law and of mechanical vignetting). size: (W, H).

    Returns:
        (H, W) float32, to multiply the linear radiance by.
    """
    if not 0.0 <= strength < 1.0:
        raise ValueError(f"vignetting strength must be in [0, 1), got {strength}")
    w, h = size
    u, v = np.meshgrid((np.arange(w) - (w - 1) / 2.0) / ((w - 1) / 2.0),
                       (np.arange(h) - (h - 1) / 2.0) / ((h - 1) / 2.0))
    corner = np.hypot(1.0, 1.0)
    return (1.0 - strength * (np.hypot(u, v) / corner) ** 2).astype(np.float32)


def auto_exposure_gain(radiance: np.ndarray, *, target: float, stops: float,
                       limits: tuple[float, float]) -> float:
    """The gain an automatic exposure sets: the mean of the image's lower half at ``target``.

    The lower half is where the ground is for a camera looking ahead (a rover's metering
    region: the sky is black or blown out and tells nothing about the ground). Then ``stops``
    more (the exposure's error, or the camera's bias), within the camera's ``limits``.

    Args:
        radiance: (H, W) float32 linear radiance of the metering camera.
        target: The lower half's mean as a share of full scale, linear (before the gamma).

    Returns:
        The gain for ``expose_image``: grey value (0-255 linear) of radiance 1.0.
    """
    mean = float(radiance[radiance.shape[0] // 2:].mean())
    if mean <= 0.0:
        return limits[1]  # nothing lit: the camera opens all the way
    return float(np.clip(target * 255.0 / mean * 2.0**stops, *limits))


def compress_jpeg(image: np.ndarray, quality: int) -> np.ndarray:
    """Encode and decode an 8-bit image as a JPEG camera would send it (block and ringing artefacts).

    Args:
        image: (H, W) uint8.
        quality: JPEG quality, 1-100.

    Returns:
        (H, W) uint8, the decoded image.
    """
    if not 1 <= quality <= 100:
        raise ValueError(f"JPEG quality must be in [1, 100], got {quality}")
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
