"""Calibration files written by hand in outside formats, for the readers' tests."""
from pathlib import Path


def write_easymocap_yaml(folder: Path, cameras, rotation: bool = False) -> None:
    """``intri.yml`` and ``extri.yml`` of ``cameras`` as EasyMocap writes them (T in metres;
    with ``rotation`` the extrinsics also hold the 3x3 ``Rot_``), written here by hand so the
    reader is tested against the format, not against our own writer."""
    import cv2

    fi = cv2.FileStorage(str(folder / "intri.yml"), cv2.FILE_STORAGE_WRITE)
    fe = cv2.FileStorage(str(folder / "extri.yml"), cv2.FILE_STORAGE_WRITE)
    names = [c.name for c in cameras]
    fi.write("names", names)
    fe.write("names", names)
    for c in cameras:
        fi.write(f"K_{c.name}", c.matrix)
        fi.write(f"dist_{c.name}", c.dist.reshape(1, 5))
        fi.write(f"W_{c.name}", c.size[0])
        fi.write(f"H_{c.name}", c.size[1])
        fe.write(f"R_{c.name}", c.rvec.reshape(3, 1))
        if rotation:
            fe.write(f"Rot_{c.name}", c.rotation)
        fe.write(f"T_{c.name}", (c.tvec / 1000.0).reshape(3, 1))
    fi.release()
    fe.release()
