// The shading pass: S = n . L + sum_i B_i at each pixel (MODEL.md "Combining edits"), the toon bands and outline.
in vec3 vPos;
in vec3 vNormal;
uniform sampler2D uParams;   // the blend pass's output (7 texels per edit, EditF), unless INLINE_BLEND
uniform int uMode;           // 0 the rig, 1 the plain toon, 2 the edit uOnly alone
uniform int uOnly;
uniform int uOutput;         // 0 toon colours, 1 tone codes ((tone + 1) * 50 / 255 in red, for tests)
uniform int uInfluence;      // tint by the edits' summed push
uniform vec3 uCamPos;
uniform vec3 uCamDir;        // forward, for orthographic views
uniform int uOrtho;
uniform float uShadowT;
uniform int uUseHi;
uniform float uHiT;
uniform int uUseOutline;
uniform float uOutlineT;
uniform vec3 uBase;
uniform float uShadeI;
uniform float uHiI;
uniform vec3 uOutlineColor;
out vec4 outColor;

#ifdef UBO_EDITS
// the blend pass's output copied into a uniform buffer (readPixels into it, on the GPU): uniform reads are
// cheaper than texture fetches in software GL
layout(std140) uniform Edits { vec4 uEdit[7 * UBO_EDITS]; };
#endif

#ifdef CULL_EDITS
// the edits that can reach the triangles of this draw (viewer.js, cullDraws): a loop of uniform length, so
// that software GL, which runs every branch for every pixel, pays only for these
uniform int uNumActive;
uniform ivec4 uActive[(CULL_EDITS + 3) / 4];
#endif

EditF loadEdit(int e) {
#if defined(INLINE_BLEND)
    return prepare(blendEdit(e), uLight);
#elif defined(UBO_EDITS)
    int i = 7 * e;
    vec4 t0 = uEdit[i], t1 = uEdit[i + 1], t2 = uEdit[i + 2], t3 = uEdit[i + 3], t4 = uEdit[i + 4], t5 = uEdit[i + 5];
    return EditF(t0.xyz, t0.w, t1.xyz, t1.w, t2.xyz, t2.w, t3.xyz, t3.w, t4.xyz, t4.w, t5.x, t5.y, t5.z, t5.w, uEdit[i + 6].x);
#else
    vec4 t0 = texelFetch(uParams, ivec2(0, e), 0), t1 = texelFetch(uParams, ivec2(1, e), 0);
    vec4 t2 = texelFetch(uParams, ivec2(2, e), 0), t3 = texelFetch(uParams, ivec2(3, e), 0);
    vec4 t4 = texelFetch(uParams, ivec2(4, e), 0), t5 = texelFetch(uParams, ivec2(5, e), 0);
    float rho = texelFetch(uParams, ivec2(6, e), 0).x;
    return EditF(t0.xyz, t0.w, t1.xyz, t1.w, t2.xyz, t2.w, t3.xyz, t3.w, t4.xyz, t4.w, t5.x, t5.y, t5.z, t5.w, rho);
#endif
}

void main() {
    vec3 p = vPos;
    vec3 n = normalize(vNormal);
    float S = dot(n, uLight);
    float B = 0.0;
    if (uMode != 1) {
#ifdef CULL_EDITS
        for (int i = 0; i < uNumActive; ++i) B += editPush(loadEdit(uActive[i >> 2][i & 3]), p, n);
#else
        for (int e = 0; e < uNumEdits; ++e) {
            if (uMode == 2 && e != uOnly) continue;
            B += editPush(loadEdit(e), p, n);
        }
#endif
    }
    S += B;
    int tone = S <= uShadowT ? 0 : 1;
    if (uUseHi == 1 && S > uHiT) tone = 2;
    vec3 v = uOrtho == 1 ? -uCamDir : normalize(uCamPos - p);
    if (uUseOutline == 1 && dot(n, v) < uOutlineT) tone = 3;
    if (uOutput == 1) {
        outColor = vec4(float(tone + 1) * 50.0 / 255.0, 0.0, 0.0, 1.0);
        return;
    }
    vec3 col = tone == 0 ? uBase * uShadeI : tone == 1 ? uBase : tone == 2 ? uBase + (vec3(1.0) - uBase) * uHiI : uOutlineColor;
    if (uInfluence == 1 && tone != 3) {
        float k = clamp(abs(B), 0.0, 1.0) * 0.65;
        col = mix(col, B > 0.0 ? vec3(1.0, 0.72, 0.0) : vec3(0.0, 0.75, 1.0), k);
    }
    outColor = vec4(col, 1.0);
}
