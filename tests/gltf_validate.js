// Validate a GLB with the Khronos glTF validator (npm gltf-validator); prints its summary as JSON.
// Used by tests/pipeline/test_animate.py: node gltf_validate.js FILE.glb (NODE_PATH points at the install).
const fs = require('fs');
const validator = require('gltf-validator');
const path = process.argv[2];
validator.validateBytes(new Uint8Array(fs.readFileSync(path)), {uri: path, maxIssues: 50})
  .then((report) => {
    const s = report.issues;
    console.log(JSON.stringify({errors: s.numErrors, warnings: s.numWarnings, infos: s.numInfos, hints: s.numHints,
      messages: s.messages.slice(0, 20).map(m => `${m.severity} ${m.code} ${m.pointer||''} ${m.message}`),
      info: {animations: report.info && report.info.animationCount, morph: report.info && report.info.maxAttributes}}));
  })
  .catch((e) => { console.error('validator failed', e); process.exit(2); });
