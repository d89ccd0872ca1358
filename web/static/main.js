// FiMa-Reader's web UI: the start, once every page's script has registered its loader (index.html
// loads this one last).
'use strict';

start().catch((e) => say(e.message, true));
