// Screenshot checks done in the page itself (the browser decodes the PNG; no image package).
"use strict";

// Arm-coloured: the console draws the measured arm in rgb(255, 140, 0) and nothing else in it.
// `probes`: CSS-pixel points [[x, y], ...] whose colours come back as `probes` ([r, g, b] each).
function analyse(page, png, state, probes = []) {
  const b64 = png.toString("base64");
  return page.evaluate(async ({ b64, state, probes }) => {
    const bytes = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
    const bmp = await createImageBitmap(new Blob([bytes], { type: "image/png" }));
    const cv = new OffscreenCanvas(bmp.width, bmp.height);
    const g = cv.getContext("2d");
    g.drawImage(bmp, 0, 0);
    const img = g.getImageData(0, 0, bmp.width, bmp.height);
    const scale = bmp.width / window.innerWidth; // device pixels per CSS pixel
    const at = (x, y) => {
      const i = (Math.round(y * scale) * img.width + Math.round(x * scale)) * 4;
      return [img.data[i], img.data[i + 1], img.data[i + 2]];
    };
    const isArm = ([r, gr, b]) => r > 220 && gr > 100 && gr < 180 && b < 60;
    // Counts over the whole image: a blank or single-colour canvas fails these.
    const counts = new Map();
    for (let i = 0; i < img.data.length; i += 4 * 7) {
      const k = (img.data[i] << 16) | (img.data[i + 1] << 8) | img.data[i + 2];
      counts.set(k, (counts.get(k) || 0) + 1);
    }
    const total = [...counts.values()].reduce((a, b) => a + b, 0);
    const top = Math.max(...counts.values());
    // Along the inner part of each segment (away from the joint discs).
    const j = state.joints_px;
    let on = 0, n = 0;
    for (let s = 0; s + 1 < j.length; s++) {
      for (const f of [0.35, 0.45, 0.55, 0.65]) {
        n++;
        if (isArm(at(j[s][0] + f * (j[s + 1][0] - j[s][0]), j[s][1] + f * (j[s + 1][1] - j[s][1])))) on++;
      }
    }
    // Points of the arm view that are far from every segment must not be arm-coloured.
    const o = state.origin_px, k = state.px_per_m;
    const far = [[-0.5, 0.1], [0.5, 0.1], [-0.45, 0.45], [0.45, 0.45], [-0.3, 0.02], [0.3, 0.02]];
    const segDist = (p) => Math.min(...j.slice(1).map((b, i) => {
      const a = j[i], ab = [b[0] - a[0], b[1] - a[1]], ap = [p[0] - a[0], p[1] - a[1]];
      const t = Math.max(0, Math.min(1, (ap[0] * ab[0] + ap[1] * ab[1]) / (ab[0] ** 2 + ab[1] ** 2 || 1)));
      return Math.hypot(ap[0] - t * ab[0], ap[1] - t * ab[1]);
    }));
    const offPts = far.map(([x, y]) => [o[0] + x * k, o[1] - y * k]).filter((p) => segDist(p) > 30);
    const off = offPts.filter((p) => isArm(at(p[0], p[1]))).length;
    return {
      distinctColours: counts.size,
      nonBackground: 1 - top / total,
      onArm: n ? on / n : 0,
      offArm: offPts.length ? off / offPts.length : 1,
      offPoints: offPts.length,
      probes: probes.map(([x, y]) => at(x, y)),
    };
  }, { b64, state, probes });
}

module.exports = { analyse };
