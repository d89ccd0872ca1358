#!/usr/bin/env python3
"""Draws docs/img/pose-frames.svg: the frames of docs/pose.md seen from above.

A robot approaches a DAH pattern on a wall. Drawn: the robot base frame (REP-103: x forward,
y left), the camera frame (z along the optical axis, x to the image's right), the pattern frame
(z out of the printed face, x to the right as printed) and the docking target, with the docking
output (x, y, theta) between the base frame and the target. Top view: z of the robot points at
the viewer. Usage: python3 docs/img/make_pose_frames.py [--out docs/img/pose-frames.svg]
Python 3 standard library only.
"""

import argparse
import math

FONT = "DejaVu Sans, Helvetica, Arial, sans-serif"
W, H = 860, 560


def arrow(x1, y1, x2, y2, colour, label=None, lx=0, ly=0, width=3):
    s = (f'<line x1="{x1:.1f}" y1="{y1:.1f}" x2="{x2:.1f}" y2="{y2:.1f}" stroke="{colour}" '
         f'stroke-width="{width}" marker-end="url(#head-{colour[1:]})"/>')
    if label:
        s += (f'<text x="{x2 + lx:.1f}" y="{y2 + ly:.1f}" fill="{colour}" font-size="17" '
              f'font-family="{FONT}" font-weight="bold">{label}</text>')
    return s


def frame(ox, oy, angle_deg, xlabel, ylabel, colour_x="#c0392b", colour_y="#27ae60", length=70):
    """Axes of a frame whose x axis points at `angle_deg` (screen, counter-clockwise from right)."""
    a = math.radians(angle_deg)
    xx, xy = ox + length * math.cos(a), oy - length * math.sin(a)
    yx, yy = ox + length * math.cos(a + math.pi / 2), oy - length * math.sin(a + math.pi / 2)
    return (arrow(ox, oy, xx, xy, colour_x, xlabel, 6, 6) + arrow(ox, oy, yx, yy, colour_y, ylabel, 6, 6) +
            f'<circle cx="{ox}" cy="{oy}" r="4" fill="#333"/>')


def text(x, y, s, size=15, colour="#222", anchor="start", weight="normal"):
    return (f'<text x="{x}" y="{y}" font-size="{size}" fill="{colour}" text-anchor="{anchor}" '
            f'font-family="{FONT}" font-weight="{weight}">{s}</text>')


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="docs/img/pose-frames.svg")
    out = ap.parse_args().out
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" viewBox="0 0 {W} {H}">',
             '<defs>']
    for c in ("c0392b", "27ae60", "2471a3", "7d3c98", "555555"):
        parts.append(f'<marker id="head-{c}" markerWidth="14" markerHeight="12" refX="12" refY="6" '
                     f'markerUnits="userSpaceOnUse" orient="auto"><path d="M0,0 L14,6 L0,12 z" fill="#{c}"/></marker>')
    parts.append('</defs><rect width="100%" height="100%" fill="white"/>')
    parts.append(text(20, 30, "Frames seen from above (robot's z and pattern's y point at you)", 18, weight="bold"))

    # The wall and the pattern on it, at the right, facing left (towards the robot).
    wx = 760
    parts.append(f'<rect x="{wx}" y="60" width="40" height="470" fill="#ddd" stroke="#999"/>')
    parts.append(text(780, 550, "wall", 14, "#666", "middle"))
    parts.append(f'<rect x="{wx - 8}" y="230" width="8" height="110" fill="#111"/>')
    px, py = wx - 8, 285
    # Pattern frame: z out of the face (screen left), x to the right as printed = the right hand of
    # someone facing it = screen down in this top view.
    parts.append(arrow(px, py, px - 80, py, "#2471a3", "z", -16, -8))
    parts.append(arrow(px, py, px, py + 70, "#c0392b", "x", 8, 4))
    parts.append(f'<circle cx="{px}" cy="{py}" r="4" fill="#333"/>')
    parts.append(text(px - 6, py - 150, "pattern", 15, "#2471a3", "end", "bold"))
    parts.append(text(px - 6, py - 132, "x right as printed, y up, z out of the face", 12, "#555", "end"))

    # Docking target: in front of the pattern (offset along z), x towards the pattern.
    tx, ty = wx - 190, 285
    parts.append(f'<circle cx="{tx}" cy="{ty}" r="30" fill="none" stroke="#7d3c98" stroke-dasharray="6,4"/>')
    parts.append(frame(tx, ty, 0, "x", "y"))
    parts.append(text(tx, ty + 56, "docking target", 15, "#7d3c98", "middle", "bold"))
    parts.append(text(tx, ty + 74, "(target offset from the pattern)", 12, "#555", "middle"))

    # The robot, turned by 20 degrees, its base frame, and the camera at its front.
    rx, ry, rot = 200, 360, 20
    a = math.radians(rot)
    corners = []
    for dx, dy in ((-80, -60), (90, -60), (90, 60), (-80, 60)):
        corners.append((rx + dx * math.cos(a) + dy * math.sin(a), ry - dx * math.sin(a) + dy * math.cos(a)))
    parts.append('<polygon points="' + " ".join(f"{x:.1f},{y:.1f}" for x, y in corners) +
                 '" fill="#f4f6f7" stroke="#555" stroke-width="2"/>')
    parts.append(frame(rx, ry, rot, "x", "y"))
    parts.append(text(rx - 30, ry + 95, "robot base (REP-103)", 15, "#222", "middle", "bold"))
    parts.append(text(rx - 30, ry + 113, "x forward, y left, z up", 12, "#555", "middle"))
    cx, cy = rx + 90 * math.cos(a), ry - 90 * math.sin(a)
    parts.append(f'<rect x="{cx - 8:.1f}" y="{cy - 8:.1f}" width="16" height="16" fill="#333" '
                 f'transform="rotate({-rot} {cx:.1f} {cy:.1f})"/>')
    # Camera frame: z along the optical axis (robot x), x to the image's right (robot -y).
    parts.append(arrow(cx, cy, cx + 75 * math.cos(a), cy - 75 * math.sin(a), "#2471a3", "z", 4, -6))
    parts.append(arrow(cx, cy, cx + 55 * math.cos(a - math.pi / 2), cy - 55 * math.sin(a - math.pi / 2),
                       "#c0392b", "x", 6, 12))
    parts.append(text(cx + 10, cy + 75, "camera (OpenCV): z optical axis, x image right, y image down", 12, "#555"))
    parts.append(text(cx - 12, cy - 40, "camera mounting", 12, "#555", "end"))

    # The docking output: x along the robot's heading, y to its left, theta to the target's heading.
    # Project the target into the robot frame (screen coordinates, y up).
    dxs, dys = tx - rx, -(ty - ry)
    fx = dxs * math.cos(a) + dys * math.sin(a)
    ex, ey = rx + fx * math.cos(a), ry - fx * math.sin(a)
    parts.append(f'<line x1="{rx}" y1="{ry}" x2="{ex:.1f}" y2="{ey:.1f}" stroke="#555" stroke-dasharray="5,4"/>')
    parts.append(arrow(ex, ey, tx, ty, "#555555", None, width=2))
    parts.append(text((rx + ex) / 2 + 10, (ry + ey) / 2 + 22, "x_mm", 15, "#555", "start", "bold"))
    parts.append(text((ex + tx) / 2 - 10, (ey + ty) / 2, "y_mm", 15, "#555", "end", "bold"))
    parts.append(f'<path d="M {rx + 120 * math.cos(a):.1f} {ry - 120 * math.sin(a):.1f} A 120 120 0 0 1 '
                 f'{rx + 120:.1f} {ry}" fill="none" stroke="#7d3c98" stroke-width="2"/>')
    parts.append(text(rx + 126, ry + 18, "theta_deg (here -20: turn right)", 13, "#7d3c98"))
    parts.append(text(20, 505, "Docking output: the target in the robot base frame. x_mm ahead, y_mm to the left,", 13))
    parts.append(text(20, 523, "theta_deg the turn to the docked heading (+ left, counter-clockwise).", 13))
    parts.append("</svg>")
    with open(out, "w", encoding="utf-8") as f:
        f.write("\n".join(parts) + "\n")


if __name__ == "__main__":
    main()
