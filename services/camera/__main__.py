"""Wiring of the camera driver.

Keys out: ``karel/camera/image`` (karel.image) at ``rate_hz`` (15 Hz).
Backends: ``sim`` (renders ``sim/truth/*`` through the run's true camera,
          ``[world.camera]``: the scene as it was at exposure time, with the
          true latency, drops, blur, rolling shutter, gain, vignetting, shadows
          and noise), ``hardware`` (OpenCV device, file or URL). Both stamp a
          frame at host receive time − ``latency_offset_ms``.
Failure:  a source that cannot open at start is a clear error (exit 2); a
          source lost while running is reopened every ``reconnect_s``.
"""

from __future__ import annotations

from services.camera.backends import CameraError, CvCamera, SimCamera
from services.camera.config import CameraConfig
from services.world.truth import realize_deployment
from shared.errors import ConfigError
from shared.images import image_body
from shared.runtime import Service, StatusPublisher, run


def main() -> None:
    svc = Service("camera", CameraConfig)
    cfg: CameraConfig = svc.config
    with svc.bus() as bus:
        if cfg.backend == "sim":
            cam = SimCamera(bus, svc.models, svc.arena(cfg.map_file), cfg, svc.seed,
                            realize_deployment(svc.deployment))
        else:
            try:
                cam = CvCamera(cfg, svc.models)
            except CameraError as exc:
                raise ConfigError(str(exc)) from None
        pub = bus.publisher(bus.keys.image, "karel.image", "camera")
        status = StatusPublisher(svc, bus, lambda: {"reconnects": getattr(cam, "reconnects", 0),
                                                    "dropped": getattr(cam, "dropped", 0)})
        last_stamp = -1
        try:
            for now in svc.loop(cfg.rate_hz):
                frame = cam.grab(now)
                if frame is not None and frame[0] > last_stamp:
                    last_stamp = frame[0]
                    pub.put(image_body(frame[1], cfg.encoding), frame[0])
                    svc.count("frames")
                status.maybe_publish()
        finally:
            cam.close()


if __name__ == "__main__":
    run(main)
