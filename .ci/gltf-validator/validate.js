// Validates GLB/glTF files with the Khronos glTF-Validator (npm `gltf-validator`).
// Usage: node validate.js FILE...; exits 1 if any file has an error or a warning.
const fs = require('fs');
const validator = require('gltf-validator');
(async () => {
  let bad = 0;
  for (const f of process.argv.slice(2)) {
    const r = await validator.validateBytes(new Uint8Array(fs.readFileSync(f)), { uri: f, maxIssues: 50 });
    const n = r.issues;
    console.log(`${f}: ${n.numErrors} errors, ${n.numWarnings} warnings, ${n.numInfos} infos`);
    for (const m of n.messages) {
      if (m.severity <= 1) console.log(`  ${m.severity === 0 ? 'error' : 'warning'} ${m.code} ${m.pointer || ''}: ${m.message}`);
    }
    if (n.numErrors > 0 || n.numWarnings > 0) bad++;
  }
  process.exit(bad ? 1 : 0);
})();
