/* QEMU mps2-an386 (Cortex-M4F, AN386 FPGA image): ZBT SSRAM1 at 0x00000000 (4 MiB, holds
 * the vector table, code and constants; QEMU loads the ELF there and boots from its vector
 * table) and ZBT SSRAM2/3 at 0x20000000 (4 MiB: data, bss, stacks). No heap. */
ENTRY(Reset_Handler)

MEMORY
{
    CODE (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
    RAM  (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

/* main (thread) stack, its MPU guard below it, and the exception (handler) stack */
MAIN_STACK_SIZE = DEFINED(MAIN_STACK_SIZE) ? MAIN_STACK_SIZE : 128K;
STACK_GUARD_SIZE = 16K;
HANDLER_STACK_SIZE = 4K;

SECTIONS
{
    .vectors : {
        KEEP(*(.vectors))
    } > CODE

    .text : {
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > CODE

    .ARM.extab : { *(.ARM.extab* .gnu.linkonce.armextab.*) } > CODE
    .ARM.exidx : {
        __exidx_start = .;
        *(.ARM.exidx* .gnu.linkonce.armexidx.*)
        __exidx_end = .;
    } > CODE

    .data : ALIGN(4) {
        __data_start = .;
        *(.data .data.*)
        . = ALIGN(4);
        __data_end = .;
    } > RAM AT > CODE
    __data_load = LOADADDR(.data);

    .bss (NOLOAD) : ALIGN(4) {
        __bss_start = .;
        *(.bss .bss.*)
        *(COMMON)
        . = ALIGN(4);
        __bss_end = .;
    } > RAM

    /* the guard is one MPU region: its size a power of two, its base aligned to it */
    .stack (NOLOAD) : ALIGN(16K) {
        __stack_guard = .;
        . += STACK_GUARD_SIZE;
        __stack_bottom = .;
        . += MAIN_STACK_SIZE;
        __stack_top = .;
        . += HANDLER_STACK_SIZE;
        __handler_stack_top = .;
    } > RAM

    /* no heap: nothing may ask for one */
    /DISCARD/ : { *(.heap) }
}
