// The blend pass: one fragment per (texel c, edit e) of a 7 x E RGBA32F target, so that the key blend and the
// edit's frame are computed once per edit and frame instead of once per pixel. Texels (EditF, model.glsl):
// [pe.xyz, G] [z.xyz, 1/(pi sigma)] [x.xyz, cos rot] [y.xyz, sin rot] [po.xyz, k_n] [bulge, bend, lambda, (2-s)/2]
// [rho, 0, 0, 0].
out vec4 outParam;
void main() {
    int c = int(gl_FragCoord.x), e = int(gl_FragCoord.y);
    EditF F = prepare(blendEdit(e), uLight);
    if (c == 0) outParam = vec4(F.pe, F.G);
    else if (c == 1) outParam = vec4(F.z, F.invPiSigma);
    else if (c == 2) outParam = vec4(F.x, F.cr);
    else if (c == 3) outParam = vec4(F.y, F.sr);
    else if (c == 4) outParam = vec4(F.po, F.kn);
    else if (c == 5) outParam = vec4(F.bulge, F.bend, F.lam, F.vexp);
    else outParam = vec4(F.rho, 0.0, 0.0, 0.0);
}
