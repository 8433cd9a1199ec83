// Prints {"width","height","colored","hash"} of a PNG screenshot: "colored" counts pixels whose
// channels differ by more than 60 (the viewer's skeleton lines; backgrounds, grid and text are
// grey), "hash" is an FNV-1a digest of the colored-pixel mask. Node built-ins only (zlib).
'use strict';
const fs = require('fs');
const zlib = require('zlib');
const buf = fs.readFileSync(process.argv[2]);
if (buf.readUInt32BE(0) !== 0x89504e47) throw new Error('not a PNG: ' + process.argv[2]);
let pos = 8, width = 0, height = 0, depth = 0, ctype = 0;
const idat = [];
while (pos < buf.length) {
  const len = buf.readUInt32BE(pos), type = buf.toString('ascii', pos + 4, pos + 8);
  const data = buf.subarray(pos + 8, pos + 8 + len);
  if (type === 'IHDR') { width = data.readUInt32BE(0); height = data.readUInt32BE(4); depth = data[8]; ctype = data[9]; }
  if (type === 'IDAT') idat.push(data);
  pos += 12 + len;
}
if (depth !== 8 || (ctype !== 2 && ctype !== 6)) throw new Error('unsupported PNG depth ' + depth + ' type ' + ctype);
const bpp = ctype === 6 ? 4 : 3, stride = width * bpp;
const raw = zlib.inflateSync(Buffer.concat(idat));
const img = Buffer.alloc(stride * height);
for (let y = 0; y < height; ++y) {
  const f = raw[y * (stride + 1)], src = raw.subarray(y * (stride + 1) + 1, (y + 1) * (stride + 1));
  for (let x = 0; x < stride; ++x) {
    const a = x >= bpp ? img[y * stride + x - bpp] : 0, b = y > 0 ? img[(y - 1) * stride + x] : 0;
    const c = x >= bpp && y > 0 ? img[(y - 1) * stride + x - bpp] : 0;
    let v = src[x];
    if (f === 1) v += a; else if (f === 2) v += b; else if (f === 3) v += (a + b) >> 1;
    else if (f === 4) { const p = a + b - c, pa = Math.abs(p - a), pb = Math.abs(p - b), pc = Math.abs(p - c);
      v += pa <= pb && pa <= pc ? a : pb <= pc ? b : c; }
    img[y * stride + x] = v & 255;
  }
}
let colored = 0, hash = 2166136261;
for (let i = 0; i < width * height; ++i) {
  const r = img[i * bpp], g = img[i * bpp + 1], bl = img[i * bpp + 2];
  const on = Math.max(r, g, bl) - Math.min(r, g, bl) > 60;
  if (on) { ++colored; hash = Math.imul(hash ^ (i & 0xffff), 16777619) >>> 0; hash = Math.imul(hash ^ (i >>> 16), 16777619) >>> 0; }
}
console.log(JSON.stringify({width, height, colored, hash}));
