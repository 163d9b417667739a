// MODEL.md version 2 in GLSL ES 3.00: the key blend and one edit's push (shadingrig's fifth implementation).
// model.glsl: the tables, the parameters struct and the push; blend.glsl: the key blend. Shared by the blend
// pass (blend.frag) and the shading pass (shade.frag). Every table of the rig is one
// RGBA32F texture, uData, read with texelFetch (no filtering, exact float32), 2048 texels a row:
//   edit e  (4 texels at uEditBase + 4e): [pivot.xyz, projection] [keyStart, keyCount, triStart, triCount]
//                                          [centre.xyz, segStart] [segCount, 0, 0, 0]
//   key k   (5 texels at uKeyBase + 5k):  [light.xyz, frame] [position.xyz, gain]
//                                          [size, rotation (deg), bend, bulge] [anisotropy, sharpness, radius, k_n]
//                                          [X_k.xyz (the key's point of the linear blend), 0]
//   triangle t (4 texels at uTriBase + 4t): [k_i, k_j, k_k, 0] [inverse row-major 0..3] [4..7] [8, 0, 0, 0]
//   segment s  (1 texel at uSegBase + s): [k_a, k_b, 0, 0]
// Key, triangle and segment indices are global (the edit's first key added), as in the OSL exporter.
precision highp float;
precision highp int;
precision highp sampler2D;

uniform sampler2D uData;
uniform int uEditBase;
uniform int uKeyBase;
uniform int uTriBase;
uniform int uSegBase;
uniform int uNumEdits;
uniform int uDrive;        // 0 light, 1 frame
uniform int uInterp;       // 0 linear (version 2), 1 spherical-gaussian (version 1)
uniform float uKappa;      // the spherical-Gaussian sharpness
uniform vec3 uLight;       // unit, towards the light, rig space
uniform float uFrame;      // frame-driven rigs
uniform vec3 uUp;          // the rig's up axis a
uniform vec3 uFwd;         // its fallback where |a . z| > 0.999

#define K_W 10.0
#define TINY 1e-20
#define AXIS_EPS2 1e-12
#define PI 3.14159265358979
#define HALF_PI 1.5707963267949

vec4 tx(int t) { return texelFetch(uData, ivec2(t & 2047, t >> 11), 0); }

// one edit's parameters at the current light (or frame): MODEL.md "Edits under changing light"
struct EditP {
    vec3 pe; float G;        // locator, gain
    float sigma; float rot; float bend; float bulge;
    float alpha; float s; float rho; float kn;
    vec3 po; float proj;     // pivot, projection (0 pivot, 1 light)
};

vec3 safeNormalize(vec3 v) { float q = dot(v, v); return q > TINY ? v / sqrt(q) : vec3(0.0); }

float smoothstep01(float x) { float c = clamp(x, 0.0, 1.0); return c * c * (3.0 - 2.0 * c); }

// MODEL.md "One edit", steps 1-9: the push B at point p with unit normal n
float editPush(EditP P, vec3 p, vec3 n, vec3 L) {
    // 1. frame
    vec3 z = P.proj > 0.5 ? L : safeNormalize(P.pe - P.po);
    vec3 a = abs(dot(uUp, z)) > 0.999 ? uFwd : uUp;
    vec3 xa = safeNormalize(cross(a, z));
    vec3 ya = cross(z, xa);
    // 2. direction to the locator
    vec3 dv = P.pe - p;
    float dd = dot(dv, dv);
    if (dd <= TINY) return 0.0;
    vec3 d = dv / sqrt(dd);
    float dx = dot(d, xa), dy = dot(d, ya), dz = dot(d, z);
    float r2 = dx * dx + dy * dy;
    bool nearAxis = r2 < AXIS_EPS2;
    if (nearAxis && dz < 0.0) return 0.0;  // the antipode
    float r = nearAxis ? 1.0 : sqrt(r2);
    float theta = atan(r, dz);
    float ratio = nearAxis ? 1.0 + r2 / 6.0 : theta / r;
    // 3. lit-sphere coordinates
    float scale = ratio / (PI * P.sigma);
    float qx = scale * dx, qy = scale * dy;
    // 4. rotation
    float ar = radians(P.rot);
    float ca = cos(ar), sa = sin(ar);
    float q1 = ca * qx - sa * qy, q2 = sa * qx + ca * qy;
    // 5. warp, w = (bulge, bend); the hemisphere mask
    float t = K_W * (P.bulge * q1 + P.bend * q2);
    if (abs(t) >= HALF_PI) return 0.0;
    float ct = cos(t), st = sin(t);
    float uw = ct * (q1 - P.bulge) - st * (q2 - P.bend) + P.bulge;
    float vw = st * (q1 - P.bulge) + ct * (q2 - P.bend) + P.bend;
    // 6. shape
    float lam = 1.0 - P.alpha;
    float I = exp(-lam * uw * uw - pow(vw * vw + TINY, (2.0 - P.s) / 2.0) / lam);
    // 7. distance falloff
    float omega = smoothstep01((P.rho - length(p - P.pe)) / (P.rho / 4.0));
    // 8. normal weight
    vec3 sv = p - P.po;
    vec3 mixn = dot(sv, sv) > TINY ? (1.0 - P.kn) * n + P.kn * (sv / sqrt(dot(sv, sv))) : n;
    float gamma = dot(mixn, mixn) > TINY ? max(dot(mixn / sqrt(dot(mixn, mixn)), d), 0.0) : 0.0;
    // 9. push
    return P.G * omega * gamma * I;
}
