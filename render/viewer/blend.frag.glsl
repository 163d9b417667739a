// The blend pass: one fragment per (parameter texel c, edit e) of a 4 × E RGBA32F target, so the key blend
// runs once per edit and frame instead of once per pixel. Texels: [pe.xyz, G] [sigma, rot, bend, bulge]
// [alpha, s, rho, k_n] [po.xyz, projection].
out vec4 outParam;
void main() {
    int c = int(gl_FragCoord.x), e = int(gl_FragCoord.y);
    EditP P = blendEdit(e);
    if (c == 0) outParam = vec4(P.pe, P.G);
    else if (c == 1) outParam = vec4(P.sigma, P.rot, P.bend, P.bulge);
    else if (c == 2) outParam = vec4(P.alpha, P.s, P.rho, P.kn);
    else outParam = vec4(P.po, P.proj);
}
